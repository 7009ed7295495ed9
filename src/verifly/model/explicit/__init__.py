"""The models built directly as numpy arrays, for Storm without PRISM text in between.

Each is the twin of a PRISM program `verifly.model` writes (tests check both agree):
`grid` the plain grid MDP (deterministic moves), `sparse` the general CSR form of
probabilistic MDPs and what a policy needs over it, `costs` cost areas as weights on
entering moves, `timed` the known-drone model time-expanded, `wind` the wind model and
`drone` the probabilistic other drone (progress encoding), each over a chosen region.
"""

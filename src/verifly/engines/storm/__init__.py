"""Storm, through stormpy 2.x: the engine classes (`engine`) and what they solve with.

On PRISM text: `text` (parse, build, check, follow; the module every Storm module may
import), `policy` (lexicographic policies) and `ties` (which choices tie, for both policy
routes). On numpy-built models: `explicit` (the plain grid, and `ExplicitStormEngine`),
`mission` (battery, cost areas, known drones), `explicit_policy` (wind, a probabilistic
drone) and `checks` (what those routes share). `child` runs every solve that keeps a
time-out in a child process.
"""

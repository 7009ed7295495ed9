"""Test machinery that ships, because users drive it too.

Fault drills and gust injection are options of `verifly fly` and `verifly sweep`, not
only of the test suite. `verifly fly --fault-engine SPEC` wraps the resolved engine in
`faulty.FaultyEngine` so one can watch the engine failsafes (hold, re-plan, recover) by
hand; `verifly fly --gust-seed N` and `verifly sweep --gusts model` inject the wind
model's drifts into the pilot's moves (`gusts.GustClient`), so a policy's guarantee can
be compared with flights that meet exactly the model's wind. The test suite drives the
same code. Nothing in the planning or flight code imports this package at module level;
only the CLI's drill flags, the sweep task, `run_mission` when its `gust_seed` is set,
and the tests do.

    faulty.py    FaultyEngine: an engine that fails on purpose
    gusts.py     the wind model's drifts injected into the pilot's moves (GustClient)
"""

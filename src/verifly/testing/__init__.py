"""Test machinery that ships, because users drive it too.

Fault drills and gust injection are options of `verifly fly` and `verifly sweep`, not
only of the test suite: `verifly fly --gust-seed N` and `verifly sweep --gusts model`
inject the wind model's drifts into the pilot's moves (`gusts.GustClient`), so a policy's
guarantee can be compared with flights that meet exactly the model's wind. So they live
in the package, but apart from the code that plans and flies: a normal flight never
imports this package; only the CLI's drill flags, the sweep task, the mission's
`gust_seed` option (imported there only when set) and the tests do.

    gusts.py     the wind model's drifts injected into the pilot's moves (GustClient)
"""

"""Test machinery that ships with verifly, because users run it too.

Fault drills and gust injection are options of `verifly fly` and `verifly sweep`
(`--fault-engine`, `--gust-seed`, `--gusts model`), not only of the test suite, so they
live in the package, but here, apart from the code that flies: nothing outside the CLI,
the sweep task and `controller.mission`'s option handling imports this subpackage.

    gusts.py     the wind model's drifts injected into the pilot's moves (GustClient)
"""

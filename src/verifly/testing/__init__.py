"""Test machinery that ships, because users drive it too.

`verifly fly --fault-engine SPEC` is a user-facing fault drill: it wraps the resolved
engine in `faulty.FaultyEngine` so one can watch the engine failsafes (hold, re-plan,
recover) by hand, and the test suite drives the same wrapper. Nothing in the planning
or flight code imports this package; only the CLI's drill flags and the tests do.
"""

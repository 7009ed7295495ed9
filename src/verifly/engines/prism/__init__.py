"""The PRISM command-line tool as an engine: the engine class (`engine`), its process
(`process`: launcher, process-group run with a time-out, failures in one line), what it
writes read back (`parsers`), its exported strategy followed (`strategy`) and policies by
the same two steps as Storm's (`policy`).
"""

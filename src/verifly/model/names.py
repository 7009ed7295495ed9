"""Identifiers PRISM cannot take, and the check every generated name passes.

PRISM's parser reserves its keywords (`prism/src/parser/PrismParser.jj`, the tokens from
`A` to `W`: model types, `module`, `init`, `clock`, `rate`, `min`, `max`, the
property operators `P`, `R`, `Pmax`, ...) and treats a few more words as built-in
functions. A variable, module, constant, formula or action with one of these names is a
syntax error there (Storm's parser is more lenient, which is how `clock` slipped
through). The scheme verifly names by: lower-case words, digits and underscores,
checked here against the list, so a name that collides fails when the model is
generated, not when a user opens it in PRISM. `tests/test_prism_names.py` compares
this list with the one the installed PRISM reports.
"""

from __future__ import annotations

import re

# The keywords of PRISM 4.10's parser (PrismParser.jj token list, COMMENT < t < NOT).
PRISM_KEYWORDS: frozenset[str] = frozenset(
    [
        "A",
        "bool",
        "clock",
        "const",
        "ctmc",
        "C",
        "double",
        "dtmc",
        "E",
        "endinit",
        "endinvariant",
        "endmodule",
        "endobservables",
        "endrewards",
        "endsystem",
        "false",
        "formula",
        "filter",
        "func",
        "F",
        "global",
        "G",
        "init",
        "invariant",
        "I",
        "int",
        "label",
        "maxmax",
        "maxmin",
        "max",
        "mdp",
        "minmax",
        "minmin",
        "min",
        "module",
        "X",
        "nondeterministic",
        "observable",
        "observables",
        "Pmaxmax",
        "Pmaxmin",
        "Pmax",
        "Pminmax",
        "Pminmin",
        "Pmin",
        "P",
        "pomdp",
        "popta",
        "probabilistic",
        "prob",
        "pta",
        "rate",
        "rewards",
        "Rmaxmax",
        "Rmaxmin",
        "Rmax",
        "Rminmax",
        "Rminmin",
        "Rmin",
        "R",
        "S",
        "stochastic",
        "system",
        "true",
        "U",
        "W",
    ]
)
# Built-in function names (PRISM's ExpressionFunc) and Storm's extra keywords: legal
# in some positions, confusing in all, so never generated either.
RESERVED_FUNCTIONS: frozenset[str] = frozenset(
    ["floor", "ceil", "round", "pow", "mod", "log", "multi", "abs", "sgn", "until"]
)
RESERVED: frozenset[str] = PRISM_KEYWORDS | RESERVED_FUNCTIONS

_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def check_ident(name: str) -> str:
    """`name` if it is a PRISM identifier no keyword or function takes; else ValueError."""
    if not _IDENT.match(name):
        raise ValueError(f"not a PRISM identifier: {name!r}")
    if name in RESERVED:
        raise ValueError(f"{name!r} is a PRISM keyword or built-in name; choose another")
    return name

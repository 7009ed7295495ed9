"""Storm on explicit models built with numpy: certified fewest-moves plans, fast.

What is certified, and how
--------------------------
Let M be the lean grid MDP of the world from the start (`verifly.model.explicit.grid`: one
state per free point reachable from the start, one choice per unit move, reward 1 per
move). Every choice of M is deterministic and costs 1, so `Rmin=? [F "goal"]` at the
start is the length d of a shortest path (an integer) or infinite, and a memoryless
deterministic scheduler attains it.

``method="corridor"`` (default). Numpy breadth-first searches (`verifly.wavefront`) from
the goal (dg) and from the start (ds) give d = dg(start); they only *choose* what is
checked, nothing below trusts them:

1. **Upper bound and the plan (Storm).** The corridor C = {points with ds + dg = d}
   (the points on shortest paths; where there are more than `corridor_cap` of them, only
   those within `tube_radius` moves of one BFS path), moves leaving C dropped, is a
   sub-MDP of M. Storm computes
   ``R{"moves"}min=? [ F "goal" ]`` on it by interval iteration with soundness forced
   (it stops only when its lower and upper bounds are within relative precision 1e-6)
   and extracts an optimal scheduler. The bounds must hold the integer d and no other
   integer, and the scheduler's run must reach the goal in d moves. The scheduler's
   choices are choices of M, so in M it attains d too: d >= the optimum of M.
2. **Lower bound: the optimum of M is >= d**, the first of these that applies:

   * ``"geometric"``, when d is the L1 distance from start to goal: every unit move
     changes the L1 distance to the goal by exactly 1, so no path is shorter. A fact,
     not a computation.
   * ``"storm"``: the region R = B & E, where B = {points with ds <= d-1} and E = the
     L1 ellipse {x : |x-start|_1 + |x-goal|_1 <= d-1}, as a model in which a move into
     E outside R goes to one absorbing state "exit" and a move out of E is dropped.
     Storm checks ``Pmax>0 [ F<=d-1 "exit" ]`` false at the start: no scheduler reaches
     "exit" within d-1 moves. The verdict is exact (every choice is deterministic, so the
     probability is exactly 0 or exactly 1; Storm finds the 0 by its step-bounded graph
     analysis). Why it proves the bound, whatever B is: a path of M reaching the goal
     within d-1 moves stays in E (each move changes |x-start|_1 and |x-goal|_1 by 1), and
     since the goal is not in B it enters E outside R at some move k <= d-1; the model has
     the same path up to k, ending in "exit". (E is a closed-form set, `l1_ellipse`; B is
     only chosen by the BFS.) Costs about d sweeps over R (about 7 ns per choice and
     step here), so it is used where that is small.
   * ``"potential"``: a numpy check, independent of the BFS code (`potential_ok`), that
     phi = min(dg, d) (d where dg is unknown) satisfies phi(goal) = 0,
     phi(start) = d and phi(x) <= phi(y) + 1 for *every* pair of neighbouring free
     points. Then along any path x0 = start .. xL = goal, d = phi(x0) <= phi(xL) + L =
     L. One vectorised pass over the grid. Not done by Storm: the certificate says so.

   ``lower="auto"`` (default) takes "storm" when R's choices times d is at most
   `storm_lower_budget` (2e7, about 0.15 s of Storm time), else "potential";
   ``lower="storm"`` / ``"potential"`` force one (after the geometric case).

Together the returned path is optimal for M with value exactly d. If a check fails (a
BFS bug), the engine falls back to ``method="full"`` and says so in `message`.

``method="full"`` gives Storm M itself (every free point reachable from the start) and
takes its sound interval-iteration value and scheduler directly: fully Storm-certified,
at the price of value iteration over the whole grid.

An unreachable goal is certified on M built with exits: Storm checks
``Pmax>0 [ F "exit" ]`` false (exact graph analysis), so the points reachable from the
start form a closed set without the goal.

Note on Storm's syntax: on an MDP, ``P>0 [...]`` means *every* scheduler (Pmin > 0);
the existential question needs ``Pmax>0``.

Hints: stormpy 2.0's `ExplicitModelCheckerHint` (a result vector from the BFS, maybe
states) was measured and made no difference to its sound solvers here, hence the
corridor.

Replanning: `solve_world(..., previous=result)` reuses the previous result's free-space
mask and rewrites only the boxes of objects added, moved or removed since (in place:
the previous result's `space` is consumed).

Time-outs are checked between phases (everything runs in-process).

Size: some 450 lines, 80 of them this docstring. The certificate above is one argument
over the corridor, full and unreachable routes and their fallbacks; the code stays
beside the proof it carries out. The tools the routes share are in
`verifly.engines.storm.checks`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, TypedDict

import numpy as np

from verifly.engines.base import (
    Capabilities,
    Engine,
    EngineResult,
    ExplicitRoute,
    PrismModel,
    TextPolicy,
)
from verifly.engines.storm.checks import Phases, check, interval_environment, potential_ok, tube
from verifly.engines.storm.policy import TIE_TOLERANCE, PolicySettings, solve_policy_text
from verifly.engines.storm.text import solve_text, storm_available, storm_capabilities
from verifly.engines.storm.ties import PMAX_PRECISION
from verifly.errors import EngineError, EngineUnavailable
from verifly.model.explicit.grid import (
    EXIT_LABEL,
    GOAL_LABEL,
    REWARD,
    ExplicitMdp,
    build,
    l1_ellipse,
    reachable_mask,
    to_storm,
)
from verifly.triples import index3
from verifly.wavefront import UNREACHED, FreeSpace, bfs, descend
from verifly.world import Grid, Index3, World

WorldKey = tuple[Grid, float, float]  # what a kept FreeSpace was built from

Method = Literal["corridor", "full"]
Lower = Literal["auto", "storm", "potential"]
DEFAULT_PRECISION = 1e-6
LEAN_NAMES = ("x", "y", "z")


class LowerBound(TypedDict, total=False):
    """The certificate's proof that no path is shorter (empty: no proof)."""

    lower_bound: int
    lower_method: str  # "geometric", "potential" or "storm"
    lower_result: str
    lower_model: str  # with "storm": the ball Storm checked
    lower_property: str


class Reuse(TypedDict, total=False):
    """What a replan can reuse: every `ExplicitResult` of one solve carries it."""

    space: FreeSpace
    ranges: dict[int, tuple[Index3, Index3]]
    world_key: WorldKey


@dataclass
class ExplicitResult(EngineResult):
    """An `EngineResult` plus what a replan can reuse and what Storm was asked."""

    path: list[Index3] = field(default_factory=list)
    certificate: dict[str, object] = field(default_factory=dict)  # written to the plan's JSON
    space: FreeSpace | None = None
    ranges: dict[int, tuple[Index3, Index3]] = field(default_factory=dict)
    world_key: WorldKey | None = None


def _world_key(world: World) -> WorldKey:
    return (world.grid, world.box_safety_scaling, world.safety_margin)


def _ranges(world: World) -> dict[int, tuple[Index3, Index3]]:
    return {obj_id: (lo, hi) for obj_id, lo, hi in world.inflated_ranges()}


def free_space(world: World, previous: ExplicitResult | None = None) -> FreeSpace:
    """The world's free mask, updated from `previous` where only some objects changed."""
    if previous is None or previous.space is None or previous.world_key != _world_key(world):
        return FreeSpace.from_blocked(world.blocked)
    space, old, new = previous.space, previous.ranges, _ranges(world)
    boxes = [old[i] for i in old if new.get(i) != old[i]]
    boxes += [new[i] for i in new if old.get(i) != new[i]]
    if boxes:
        blocked = world.blocked  # one threshold pass; only the changed boxes are copied
        for lo, hi in boxes:
            sl = tuple(slice(a, b + 1) for a, b in zip(lo, hi, strict=True))
            space.update(lo, blocked[sl])
    return space


class ExplicitStormEngine(Engine):
    """Storm via stormpy on numpy-built models; see the module docstring for the certificate."""

    name = "storm"  # the model checker is Storm; `encoding` names the route

    def __init__(
        self,
        *,
        method: Method = "corridor",
        lower: Lower = "auto",
        precision: float = DEFAULT_PRECISION,
        storm_lower_budget: float = 2e7,
        corridor_cap: int = 20_000,
        tube_radius: int = 2,
        tie: float = TIE_TOLERANCE,
        pmax_precision: float = PMAX_PRECISION,
    ) -> None:
        if method not in ("corridor", "full"):
            raise ValueError(f"method must be 'corridor' or 'full', not {method!r}")
        if lower not in ("auto", "storm", "potential"):
            raise ValueError(f"lower must be 'auto', 'storm' or 'potential', not {lower!r}")
        self.method = method
        self.lower = lower
        self.precision = precision
        self.storm_lower_budget = storm_lower_budget
        self.corridor_cap = corridor_cap
        self.tube_radius = tube_radius
        self.tie = float(tie)  # for the policy routes (`explicit_policy`)
        self.pmax_precision = float(pmax_precision)  # their promise, pmax - probability

    @property
    def capabilities(self) -> Capabilities:
        return storm_capabilities(isolate=False)

    def explicit_solver(self, route: ExplicitRoute) -> ExplicitStormEngine:
        """This engine (its method, bounds and precision)."""
        return self

    def solve_policy(self, model: PrismModel, *, workdir: Path, timeout: float) -> TextPolicy:
        """The text route's policy, by Storm in this process (as `StormPolicyEngine`)."""
        settings = PolicySettings(tie=self.tie, promise=self.pmax_precision)  # POLICY_PRECISION
        return solve_policy_text(model, settings, workdir=workdir, timeout=timeout, isolate=False)

    def available(self) -> tuple[bool, str]:
        try:
            import stormpy
            from stormpy.developer import storage
        except ImportError as exc:
            return False, f"stormpy is not installed ({exc}); pip install 'stormpy>=2,<3'"
        if not hasattr(storage, "UmbImportOptions"):
            return False, f"stormpy {stormpy.__version__} cannot read UMB archives (need 2.x)"
        return True, f"stormpy {stormpy.__version__}"

    def solve(self, model: PrismModel, *, workdir: Path, timeout: float) -> EngineResult:
        """The Engine contract: a PRISM model with `meta["world"]` goes the explicit route.

        Any other model is checked from its text by the Storm engine in this process.
        """
        world = model.meta.get("world") if model.meta else None
        if isinstance(world, World):
            return self.solve_world(world, model.meta_point("start"), timeout=timeout)
        ok, why = storm_available()
        if not ok:
            raise EngineUnavailable(why)
        return solve_text(
            model, workdir=workdir, timeout=timeout, precision=self.precision, isolate=False
        )

    def solve_world(
        self,
        world: World,
        start: Index3 | None = None,
        goal: Index3 | None = None,
        *,
        previous: ExplicitResult | None = None,
        timeout: float = 120.0,
    ) -> ExplicitResult:
        """Certified fewest-moves path from `start` (default: the world's) to the goal.

        `previous` is an earlier result on the same grid (e.g. before a box appeared):
        its free mask is reused and updated only where objects changed.
        """
        ok, why = self.available()
        if not ok:
            raise EngineUnavailable(why)
        ph = Phases(timeout)
        s = index3(world.start_index if start is None else start)
        g = index3(world.goal_index if goal is None else goal)
        for what, p in (("start", s), ("goal", g)):
            if not world.grid.contains(p):
                raise ValueError(f"{what} {p} is outside the grid {world.shape}")
        space = free_space(world, previous)
        extra: Reuse = dict(space=space, ranges=_ranges(world), world_key=_world_key(world))
        ph.done("mask")
        if not (space.is_free(s) and space.is_free(g)):
            blocked = " and ".join(
                w for w, p in (("start", s), ("goal", g)) if not space.is_free(p)
            )
            return ExplicitResult(self.name, math.inf, [], 0, 0, ph.timings,
                                  message=f"{blocked} inside an obstacle: nothing to check",
                                  **extra)  # fmt: skip
        if self.method == "full":
            return self._full(space, s, g, ph, extra)
        return self._corridor(space, s, g, ph, extra)

    # -- the two routes ----------------------------------------------------------------
    def _corridor(
        self, space: FreeSpace, s: Index3, g: Index3, ph: Phases, extra: Reuse
    ) -> ExplicitResult:
        """A path on the corridor of shortest paths, then a proof that none is shorter;
        the full route when either fails (it also certifies unreachability)."""
        sf, gf = space.flat(s), space.flat(g)
        dg = bfs(space, gf, stop=sf)
        if dg[sf] == UNREACHED:
            ph.done("bfs")
            return self._full(space, s, g, ph, extra)  # certifies unreachability
        dist = _Distances(space, s, g, sf, gf, bfs(space, sf, stop=gf), dg, int(dg[sf]))
        ph.done("bfs")
        out = self._plan_corridor(dist, ph, extra)
        d = dist.d
        if not out.certificate.get("value_ok"):
            full = self._full(space, s, g, ph, extra)
            full.message = f"corridor value {out.value} is not {d}; solved in full"
            return full
        cert, failed = self._lower_bound(dist, ph, out)
        if failed is not None:
            full = self._full(space, s, g, ph, extra)
            full.message = failed
            return full
        out.certificate.update(cert)
        out.precision += f"; lower bound {d}: " + (
            cert.get("lower_property", "") + " false (Storm)"
            if cert["lower_method"] == "storm"
            else f"{cert['lower_method']} ({cert['lower_result']})"
        )
        return out

    def _plan_corridor(self, dist: _Distances, ph: Phases, extra: Reuse) -> ExplicitResult:
        """Storm's fewest moves on the points of shortest paths (a tube round one of them
        when there are too many)."""
        space, s, g = dist.space, dist.s, dist.g
        ds, dg, d = dist.ds, dist.dg, dist.d
        on_shortest = (ds != UNREACHED) & (dg != UNREACHED) & (ds + dg == d)
        scope = "the corridor sub-MDP (points on shortest paths)"
        if np.count_nonzero(on_shortest) > self.corridor_cap:
            # Many shortest paths (open space): keep those near one of them.
            on_shortest = tube(space, descend(space, dg, dist.sf), on_shortest, self.tube_radius)
            scope = (
                "the corridor sub-MDP (points on shortest paths within "
                f"{self.tube_radius} moves of one BFS path)"
            )
        corridor = build(space, on_shortest, s, g)
        ph.done("build")
        return self._plan_on(corridor, d, ph, extra, scope=scope)

    def _lower_bound(
        self, dist: _Distances, ph: Phases, out: ExplicitResult
    ) -> tuple[LowerBound, str | None]:
        """(certificate that no path is shorter than d, None) or ({}, why it failed).

        Geometric when d is the L1 distance; else Storm on a ball of the points within
        d-1 moves, or the potential check when that ball is too big (`lower="auto"`).
        """
        space, s, g, d = dist.space, dist.s, dist.g, dist.d
        l1 = sum(abs(a - b) for a, b in zip(s, g, strict=True))
        if d == l1:
            return {
                "lower_bound": d,
                "lower_method": "geometric",
                "lower_result": f"d equals the L1 distance {l1}: every move changes the L1 "
                "distance to the goal by 1",
            }, None
        lower = self.lower
        if lower in ("auto", "storm"):
            # Short paths (<= d-1 moves) stay in the L1 ellipse E; the ball B bounds what
            # the BFS says is reachable in d-1 moves; Storm gets B & E.
            region = l1_ellipse(space, s, g, d - 1)
            ball_mask = (dist.ds != UNREACHED) & (dist.ds < d) & region
            # ~6 choices a point; Storm's bounded search costs about d sweeps of it
            work = 6 * int(np.count_nonzero(ball_mask)) * d
            if lower == "auto":
                lower = "storm" if work <= self.storm_lower_budget else "potential"
            if lower == "storm":
                return _storm_lower(space, s, g, d, ball_mask, region, ph, out)
        ok = potential_ok(space, dist.dg, dist.sf, dist.gf, d)
        ph.done("check_lower")
        if not ok:
            return LowerBound(), "potential check of the lower bound failed; solved in full"
        return {
            "lower_bound": d,
            "lower_method": "potential",
            "lower_result": "phi=min(dg,d) is 1-Lipschitz over all free neighbours "
            "(numpy check, not Storm)",
        }, None

    def _full(
        self, space: FreeSpace, s: Index3, g: Index3, ph: Phases, extra: Reuse
    ) -> ExplicitResult:
        reach = reachable_mask(space, s, g)
        ph.done("bfs")
        if not reach[space.flat(g)]:
            return self._unreachable(space, reach, s, g, ph, extra)
        mdp = build(space, reach, s, g)
        ph.done("build")
        return self._plan_on(mdp, None, ph, extra, scope="")

    def _plan_on(
        self,
        mdp: ExplicitMdp,
        d: int | None,
        ph: Phases,
        extra: Reuse,
        *,
        scope: str,
    ) -> ExplicitResult:
        """Storm's Rmin and scheduler on `mdp`, followed from the start to the goal."""
        model = to_storm(mdp)
        ph.done("load")
        env, desc = interval_environment(self.precision)
        formula = f'R{{"{REWARD}"}}min=? [ F "{GOAL_LABEL}" ]'
        result = check(model, formula, extract_scheduler=True, environment=env)
        bounded = result[mdp.start]
        value = float(bounded.value)
        lo = float(bounded.lower) if bounded.has_lower else -math.inf
        hi = float(bounded.upper) if bounded.has_upper else math.inf
        ph.done("check")
        path: list[Index3] = []
        cost = 0.0  # the run's reward: its moves, or its weights (`ExplicitMdp.weights`)
        reward = mdp.reward if mdp.weights is not None else None
        if math.isfinite(value):
            scheduler = result.get_scheduler()
            state, seen = mdp.start, {mdp.start}
            path.append(mdp.point(state))
            while state != mdp.goal:
                choice = scheduler.get_choice(state).get_deterministic_choice()
                if reward is not None:
                    cost += float(reward[int(mdp.choice_start[state]) + int(choice)])
                state, _ = mdp.successor(state, choice)
                if state in seen:
                    raise EngineError(f"Storm's scheduler loops at {mdp.point(state)}")
                seen.add(state)
                path.append(mdp.point(state))
        ph.done("run")
        moves = len(path) - 1 if reward is None else round(cost)
        # The optimum is an integer (see module docstring; integer weights keep it one):
        # the bounds pin it when they hold exactly one integer, the path's reward.
        value_ok = math.isfinite(value) and moves - 1 < lo <= moves <= hi < moves + 1
        if d is not None:
            value_ok = value_ok and moves == d
        corridor = bool(scope)
        scope = scope or "the full model"
        certificate: dict[str, object] = {
            "method": "corridor" if corridor else "full",
            "property": formula,
            "model": f"{scope}: {mdp.states} states, {mdp.choices} choices",
            "bounds": [lo, hi],
            "solver": desc,
            "value_ok": value_ok,
        }
        precision = f"{desc}; Rmin in [{lo:.9g}, {hi:.9g}] on {scope}"
        if value_ok:
            value = float(moves)
            precision += f"; exact optimum {moves} (integer in the bounds)"
        run = [dict(zip(LEAN_NAMES, p, strict=True)) for p in path]
        return ExplicitResult(self.name, value, run, mdp.states, mdp.choices, ph.timings,
                              precision=precision, choices=mdp.choices, path=path,
                              certificate=certificate, **extra)  # fmt: skip

    def _unreachable(
        self,
        space: FreeSpace,
        reach: np.ndarray,
        s: Index3,
        g: Index3,
        ph: Phases,
        extra: Reuse,
    ) -> ExplicitResult:
        mdp, formula, escapes = _leaves(space, reach, s, g, ph, "check")
        if escapes or mdp.goal is not None:
            raise EngineError(f"reachable set from {s} is not closed ({formula} holds)")
        certificate: dict[str, object] = {"method": "unreachable", "property": formula, "result": "false",
                       "model": f"reachable set with exit: {mdp.states} states"}  # fmt: skip
        return ExplicitResult(self.name, math.inf, [], mdp.states, mdp.choices, ph.timings,
                              precision=f"exact: Storm graph analysis, {formula} false "
                              f"on the {mdp.states - 1} points reachable from {s}",
                              choices=mdp.choices, certificate=certificate,
                              message=f"goal {g} is not reachable from {s}", **extra)  # fmt: skip


@dataclass(frozen=True)
class _Distances:
    """The corridor route's problem and its BFS: moves from the start (`ds`) and to the
    goal (`dg`)."""

    space: FreeSpace
    s: Index3
    g: Index3
    sf: int  # the start's flat index
    gf: int  # the goal's
    ds: np.ndarray
    dg: np.ndarray
    d: int  # the fewest moves, start to goal


def _leaves(
    space: FreeSpace,
    mask: np.ndarray,
    s: Index3,
    g: Index3,
    ph: Phases,
    phase: str,
    within: int | None = None,
    exits: np.ndarray | None = None,
) -> tuple[ExplicitMdp, str, bool]:
    """Storm's exact graph analysis: can a run from `s` leave `mask` (into `exits`;
    default anywhere) within `within` moves (None: ever)? The leaky model, the formula
    and the answer; its check is timed as `phase`."""
    mdp = build(space, mask, s, g, leak=True, exits=exits)
    ph.done("build")
    model = to_storm(mdp, rewards=False)
    ph.done("load")
    bound = "" if within is None else f"<={within}"
    formula = f'Pmax>0 [ F{bound} "{EXIT_LABEL}" ]'
    result = check(model, formula, only_initial_states=True)
    leaves = bool(result[mdp.start])
    ph.done(phase)
    return mdp, formula, leaves


def _storm_lower(
    space: FreeSpace,
    s: Index3,
    g: Index3,
    d: int,
    ball_mask: np.ndarray,
    region: np.ndarray,
    ph: Phases,
    out: ExplicitResult,
) -> tuple[LowerBound, str | None]:
    """Storm's proof that no run of d-1 moves leaves the ball `B & E` toward the goal;
    the ball's size is added to `out`'s."""
    ball, formula, shorter = _leaves(space, ball_mask, s, g, ph, "check_lower", d - 1, region)
    if shorter:
        return LowerBound(), f"lower-bound check failed ({formula} holds); solved in full"
    out.states += ball.states
    out.transitions += ball.choices
    return {
        "lower_bound": d,
        "lower_method": "storm",
        "lower_model": f"ball ds<={d - 1} within the L1 ellipse, with exit: "
        f"{ball.states} states, {ball.choices} choices",
        "lower_property": formula,
        "lower_result": "false at the start (Storm, exact)",
    }, None

"""The Python API (`verifly/__init__.py`, `verifly/api.py`): the face the CLI is a client of.

Its documentation is its tutorial, run here as doctests: the README's "Python API"
section and the module docstrings. The examples that fly are in the slow tier by hand
(`slow` marker): the tier rule reads a test's code, and these calls are in README text.
The rest states the contract: the command's JSON is the API's result, options are
refused as the flags are, `import verifly` loads no library, every public function is
typed.
"""

from __future__ import annotations

import doctest
import inspect
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

import verifly
import verifly.api
from verifly.cli.main import main
from verifly.errors import InputError

README = Path(__file__).resolve().parents[1] / "README.md"
FLIES = ("verifly.fly(", "verifly.sweep(")


def readme_blocks() -> list[tuple[int, str]]:
    """(line, text) of each ```pycon block of the README's Python API section."""
    text = README.read_text(encoding="utf-8")
    start = text.index("\n## Python API\n")
    end = text.index("\n## ", start + 1)
    out = []
    for m in re.finditer(r"^```pycon\n(.*?)^```$", text[start:end], re.M | re.S):
        out.append((text.count("\n", 0, start + m.start(1)) + 1, m.group(1)))
    return out


def run_doctests(tests: list[doctest.DocTest]) -> None:
    """Run the doctests in order (one namespace per test); fail with doctest's report."""
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    report: list[str] = []
    failed = tried = 0
    for test in tests:
        result = runner.run(test, out=report.append)
        failed, tried = failed + result.failed, tried + result.attempted
    assert tried > 0
    assert failed == 0, "".join(report)


def readme_doctest(blocks: list[tuple[int, str]]) -> doctest.DocTest:
    parser = doctest.DocTestParser()
    examples = []
    for line, text in blocks:
        for ex in parser.get_examples(text):
            ex.lineno += line - 1
            examples.append(ex)
    return doctest.DocTest(examples, {}, "README.md: Python API", str(README), 0, None)


def test_readme_examples_that_do_not_fly(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # plan's default run folder is ./runs
    blocks = [(n, b) for n, b in readme_blocks() if not any(f in b for f in FLIES)]
    assert blocks
    run_doctests([readme_doctest(blocks)])


@pytest.mark.slow(why="the README's Python API section flies the demo (verifly.fly)")
def test_readme_examples_all(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    blocks = readme_blocks()
    assert any(f in b for f in FLIES for _, b in blocks)
    run_doctests([readme_doctest(blocks)])
    (flight,) = (tmp_path / "runs").glob("fly-*")
    assert json.loads((flight / "summary.json").read_text())["outcome"] == "goal"


def test_module_docstrings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    finder = doctest.DocTestFinder()
    tests = [t for m in (verifly, verifly.api) for t in finder.find(m) if t.examples]
    assert {t.name for t in tests} >= {"verifly", "verifly.api"}
    run_doctests(tests)


def test_plan_is_what_the_command_prints(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["plan", "demo", "--json", "--out", str(tmp_path / "cli")]) == 0
    printed = json.loads(capsys.readouterr().out)
    p = verifly.plan("demo", out=tmp_path / "api")
    made = json.loads(p.to_json())
    assert list(made) == list(printed)  # the same keys, in the same order
    differ = {"out", "model_file", "timings"}  # where, and how long
    assert {k: v for k, v in made.items() if k not in differ} == {
        k: v for k, v in printed.items() if k not in differ
    }
    assert (tmp_path / "api" / "plan.json").read_text() == p.to_json(indent=2) + "\n"
    assert p.to_dict(run=True) == made and "world" not in p.to_dict()
    assert (p.moves, p.objective, p.value, p.path[0]) == (39, "min moves", 39.0, (40, 51, 2))


def test_check_is_what_the_command_prints(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "demo", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert verifly.check("demo").to_dict() == printed
    assert verifly.check(verifly.load("demo")).to_dict() == printed


def test_options_are_refused_as_the_flags_are(tmp_path: Path) -> None:
    demo = verifly.load("demo")
    cases = [
        (lambda: verifly.plan(demo, airsim="[::1]:1"), "airsim: '[::1]' is IPv6"),
        (lambda: verifly.plan(demo, airsim="host:99999"), "airsim: port '99999' must be 1..65535"),
        (lambda: verifly.plan(demo, encoding="fast"), "encoding='fast': choose from auto"),
        (lambda: verifly.plan(demo, discovery="radar"), "discovery='radar': choose from scene"),
        (lambda: verifly.plan(demo, engine="strom"), "did you mean 'storm'"),
        (lambda: verifly.check("demo", max_states=0), "max_states: 0: must be greater than 0"),
        (lambda: verifly.check("demo", max_states=1.5), "(as planning.max_states"),
        (lambda: verifly.load(demo, max_states=10), "loaded already"),
    ]
    for call, words in cases:
        with pytest.raises(InputError) as exc:
            call()
        assert words in str(exc.value)
    assert not any(tmp_path.iterdir())  # refused before anything was written


def test_sweep_is_the_function_whichever_is_imported_first() -> None:
    import verifly.sweep.runner
    from verifly.sweep import build_spec

    assert verifly.sweep is verifly.api.sweep
    assert sys.modules["verifly.sweep"].build_spec is build_spec  # the package is there
    assert verifly.sweep.__module__ == "verifly.api"


def test_the_face_is_flat_typed_and_documented() -> None:
    for name in verifly.__all__:
        assert getattr(verifly, name) is not None, name
    with pytest.raises(AttributeError):
        _ = verifly.no_such_name
    for name in ("load", "plan", "fly", "sweep", "check"):
        fn = getattr(verifly, name)
        sig = inspect.signature(fn)  # annotations as text: the types are imported for mypy
        assert fn.__doc__, name
        assert sig.return_annotation is not inspect.Signature.empty, name
        untyped = [p for p in sig.parameters.values() if p.annotation is inspect.Parameter.empty]
        assert not untyped, (name, untyped)


def test_importing_verifly_loads_no_library() -> None:
    """Only the calls load what they need (a fresh interpreter: this one has it all)."""
    code = (
        "import sys, verifly\n"
        "heavy = ('stormpy', 'dask', 'distributed', 'matplotlib', 'scipy', 'pyarrow',"
        " 'pydantic', 'numpy')\n"
        "print([m for m in heavy if m in sys.modules])\n"
        "verifly.load('demo'); verifly.Plan\n"
        "print([m for m in heavy[:6] if m in sys.modules])\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    ).stdout.splitlines()
    assert out == ["[]", "[]"]


@pytest.mark.slow(why="verifly.fly and verifly.sweep, refused before anything starts")
def test_fly_and_sweep_refuse_bad_options(tmp_path: Path) -> None:
    cases = [
        (lambda: verifly.fly("demo", clock_speed=0), "(as sim.clock_speed in a scenario file)"),
        (lambda: verifly.fly("demo", clock_speed=True), "clock_speed: True: must be a valid"),
        (lambda: verifly.fly("demo", hold_timeout=-1.0), "hold_timeout: -1.0: must be greater"),
        (lambda: verifly.fly("demo", gust_seed=1.5), "gust_seed: 1.5 is not a whole number"),
        (
            lambda: verifly.fly("demo", out=tmp_path, write_objects=tmp_path),
            "refusing to overwrite",
        ),
        (lambda: verifly.sweep("wind", seeds=[-1]), "seeds: (-1,): need one or more"),
        (lambda: verifly.sweep("wind", seeds=[1, 1]), "a seed is given twice"),
        (lambda: verifly.sweep("wind", seeds="3:1"), "--seeds '3:1': need 0 <= A < B"),
        (lambda: verifly.sweep("wind", workers=0), "--workers must be at least 1"),
        (lambda: verifly.sweep("wind", clock_speed=1e9), "clock_speed: 1000000000.0: must be"),
        (lambda: verifly.sweep("wind", vary=["wind.sucess=0.8"]), "did you mean 'wind.success'"),
    ]
    for call, words in cases:
        with pytest.raises(InputError) as exc:
            call()
        assert words in str(exc.value)
    assert not any(tmp_path.iterdir())

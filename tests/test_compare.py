"""``weir compare``: both boundary methods on one small scene, a report and plots.

One comparison of a dam collapsing onto a sphere (280 fluid particles, 2
frames, 4 bakes) is shared by most tests; the others use a scene without
obstacles or bakes that blow up, which take a fraction of a second.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from conftest import read_manifest, toml_dumps
from weir import compare as compare_module
from weir.cli import compare as compare_command
from weir.compare import PLOTS, REPORT_NAME, compare, run_comparison
from weir.errors import SimulationError, WeirError
from weir.scene import load_scene

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RUNS = ("nie-even", "ihmsen-even", "nie-random", "ihmsen-random")

#: 5 x 8 x 7 = 280 particles at r = 0.025 m collapsing onto a sphere of
#: radius 0.1 m; 20 steps per frame.
SCENE = {
    "simulation": {"particle_radius": 0.025, "time_step": 0.002, "fps": 25, "frames": 2,
                   "threads": 1, "adaptive": False},
    "container": {"min": [0.0, 0.0, 0.0], "max": [0.6, 0.4, 0.5]},
    "fluid_box": [{"min": [0.0, 0.0, 0.0], "max": [0.25, 0.4, 0.35]}],
    "obstacle": [{"shape": "sphere", "scale": 0.2, "translation": [0.4, 0.2, 0.1]}],
}
PARTICLES = 280


def write(folder: Path, scene: dict, name: str = "scene.toml") -> Path:
    path = folder / name
    path.write_text(toml_dumps(scene), encoding="utf-8")
    return path


def table(report: str, first_header: str) -> list[dict[str, str]]:
    """The rows of the Markdown table whose header starts with ``first_header``."""
    lines = report.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"| {first_header} |"))
    cells = lambda line: [c.strip() for c in line.strip().strip("|").split("|")]
    head = cells(lines[start])
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append(dict(zip(head, cells(line))))
    return rows


def number(cell: str) -> float:
    return float(cell.replace(",", ""))


@pytest.fixture(scope="module")
def sphere(tmp_path_factory):
    """A comparison of the sphere scene: (report path, report text, stderr text)."""
    tmp = tmp_path_factory.mktemp("compare")
    stderr = io.StringIO()
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stderr(stderr):
        mp.setenv("WEIR_CACHE_DIR", str(tmp / "cache"))
        report = compare(load_scene(write(tmp, SCENE)), tmp / "out")
    return report, report.read_text(encoding="utf-8"), stderr.getvalue()


def test_report_has_table1_with_both_methods(sphere):
    report, text, _ = sphere
    assert report.name == REPORT_NAME and report.is_file()
    rows = table(text, "Scene")
    assert [r["Sampling"] for r in rows] == ["even", "random"]
    for r in rows:
        assert r["Scene"] == "scene"
        assert number(r["Fluid particles"]) == PARTICLES
        assert r["Boundary particles"] == "n/a" or number(r["Boundary particles"]) > 0
        assert number(r["Time step (s)"]) == pytest.approx(0.002)
        for method in ("nie", "ihmsen"):
            assert number(r[f"{method} s/step"]) > 0
            assert 3 <= number(r[f"{method} iterations"]) <= 50
            assert number(r[f"{method} max leaks"]) >= 0
            assert 0 < number(r[f"{method} near-boundary error (%)"]) < 100
        ratio = number(r["ihmsen / nie"])
        assert ratio == pytest.approx(number(r["ihmsen s/step"]) / number(r["nie s/step"]),
                                      rel=0.05)


def test_with_adaptive_steps_the_ratio_is_of_the_time_per_frame(tmp_path, monkeypatch):
    """With adaptive steps the methods take their own steps, so s/step would
    compare unlike steps: the table shows each method's steps, and the
    ratio is of the solver time per frame."""
    monkeypatch.setenv("WEIR_CACHE_DIR", str(tmp_path / "cache"))
    scene = {**SCENE, "simulation": {**SCENE["simulation"], "adaptive": True}}
    report = compare(load_scene(write(tmp_path, scene)), tmp_path / "out", samplings=("even",))
    row = table(report.read_text(encoding="utf-8"), "Scene")[0]
    assert row["Time step (s)"] == "adaptive"
    steps = {m: number(row[f"{m} steps"]) for m in ("nie", "ihmsen")}
    assert all(n >= 2 for n in steps.values())  # at least one step per frame
    runs = {m: [json.loads(t)["stats"] for t in (tmp_path / "out" / f"{m}-even" / "frames.jsonl")
                .read_text().splitlines()] for m in ("nie", "ihmsen")}
    assert {m: sum(s["steps"] for s in r) for m, r in runs.items()} == steps
    per_frame = {m: np.mean([s["wall_time"] for s in r]) for m, r in runs.items()}
    assert number(row["ihmsen / nie (time per frame)"]) == pytest.approx(
        per_frame["ihmsen"] / per_frame["nie"], abs=0.006)


def test_report_counts_the_fluid_that_was_baked(tmp_path, monkeypatch):
    """A sphere inside the fluid box: the fluid in it is left out, and both
    tables give the count baked, the parameters also the scene's."""
    monkeypatch.setenv("WEIR_CACHE_DIR", str(tmp_path / "cache"))
    scene = dict(SCENE, obstacle=[{"shape": "sphere", "scale": 0.2,
                                   "translation": [0.125, 0.2, 0.15]}])
    with contextlib.redirect_stderr(io.StringIO()):
        text = compare(load_scene(write(tmp_path, scene)), tmp_path / "out",
                       samplings=("even",), frames=1).read_text(encoding="utf-8")
    baked = {number(r["Fluid particles"]) for r in table(text, "Scene")}
    assert len(baked) == 1 and 0 < baked.pop() < PARTICLES
    row = next(r for r in table(text, "Parameter") if r["Parameter"] == "Fluid particles")
    assert row["Value"].endswith(f"of the scene's {PARTICLES} (the rest lay inside or against "
                                 "obstacles)")


def test_report_has_settling_table(sphere):
    _, text, _ = sphere
    rows = table(text, "Sampling")
    assert {(r["Sampling"], r["Method"]) for r in rows} == {
        (s, m) for s in ("even", "random") for m in ("nie", "ihmsen")}
    for r in rows:
        assert r["Frames"] == "2"
        assert number(r["Final kinetic energy (J)"]) > 0  # the dam is still collapsing
        assert 0 < number(r["Final / peak"]) <= 1
        assert number(r["Flying, last frame"]) <= number(r["Flying, max"])


def test_report_states_command_and_links_exist(sphere):
    report, text, _ = sphere
    assert "weir compare " in text and "scene.toml --out " in text
    assert "| Time step | 0.002 s, 20 steps per frame |" in text
    links = re.findall(r"\]\(([^)]+)\)", text)
    assert set(PLOTS) <= set(links)
    assert {f"{name}/manifest.json" for name in RUNS} <= set(links)
    for link in links:
        assert (report.parent / link).is_file(), link


@pytest.mark.parametrize("name", PLOTS)
def test_plots_are_png(sphere, name):
    path = sphere[0].parent / name
    assert path.read_bytes()[:8] == PNG_MAGIC
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 300


@pytest.mark.parametrize("name", RUNS)
def test_each_bake_has_a_complete_manifest(sphere, name):
    manifest = read_manifest(sphere[0].parent / name)
    method, sampling = name.split("-")
    assert manifest["status"] == "complete"
    assert manifest["frames"] == [1, 2]
    assert manifest["parameters"]["simulation"]["method"] == method
    assert {o["sampling"] for o in manifest["parameters"]["obstacle"]} == {sampling}
    assert all(s["leaks"] == 0 for s in manifest["frame_stats"])


def test_progress_has_a_line_per_bake_start_and_end(sphere):
    lines = [l for l in sphere[2].splitlines() if l.startswith("weir: compare [")]
    assert len(lines) == 2 * len(RUNS)
    for i, name in enumerate(RUNS):
        assert lines[2 * i].startswith(f"weir: compare [{i + 1}/4] {name}: baking")
        assert lines[2 * i + 1].startswith(f"weir: compare [{i + 1}/4] {name}: complete")


def test_failed_bake_is_recorded_and_others_go_on(tmp_path, monkeypatch):
    scene = {k: v for k, v in SCENE.items() if k != "obstacle"}
    real_bake = compare_module.bake

    def bake(scene, out_dir, **kwargs):
        if scene.simulation.method == "ihmsen":
            raise SimulationError("simulation blew up at frame 1 (a test)")
        return real_bake(scene, out_dir, **kwargs)

    monkeypatch.setattr(compare_module, "bake", bake)
    result = run_comparison(load_scene(write(tmp_path, scene)), tmp_path / "out",
                            frames=1, progress=False)
    assert [(r.name, r.status) for r in result.runs] == [("nie-none", "complete"),
                                                         ("ihmsen-none", "failed")]
    text = result.report.read_text()
    assert "no obstacles" in text
    (row,) = table(text, "Scene")
    assert row["Sampling"] == "none"
    assert number(row["nie s/step"]) > 0
    assert row["ihmsen s/step"] == "n/a" and row["ihmsen / nie"] == "n/a"
    bakes = {r["Method"]: r for r in table(text, "Folder")}
    assert bakes["ihmsen"]["Status"] == "failed" and bakes["ihmsen"]["Frames"] == "0"
    assert "blew up at frame 1 (a test)" in bakes["ihmsen"]["Message"]
    for name in PLOTS:
        assert (tmp_path / "out" / name).read_bytes()[:8] == PNG_MAGIC


def command_line(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="weir")
    compare_command.add_parser(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def test_command_line_hook_blow_ups(tmp_path, capsys):
    """Water thrown at 40 m/s blows up both bakes at their first step: the
    report records both failures with their messages, and the exit status is 1."""
    scene = {k: v for k, v in SCENE.items() if k != "obstacle"}
    scene["fluid_box"] = [{**scene["fluid_box"][0], "velocity": [40.0, 0.0, 0.0]}]
    out = tmp_path / "out"
    args = command_line(["compare", str(write(tmp_path, scene)), "--out", str(out),
                         "--frames", "1", "--threads", "1", "-q"])
    assert args.run(args) == 1
    err = capsys.readouterr().err
    assert "2 of 2 bakes failed (nie-none, ihmsen-none)" in err
    text = (out / REPORT_NAME).read_text()
    rows = table(text, "Folder")
    assert [r["Status"] for r in rows] == ["failed", "failed"]
    assert all("blew up at frame 1" in r["Message"] for r in rows)
    assert "--frames 1 --threads 1" in text
    for name in ("nie-none", "ihmsen-none"):
        assert read_manifest(out / name)["status"] == "failed"


def test_command_line_options():
    args = command_line(["compare", "s.toml", "--out", "o", "--samplings", "vertices,even",
                         "--resolution", "paper"])
    assert args.samplings == ("vertices", "even") and args.resolution == "paper"
    assert args.frames is None and args.threads is None and not args.quiet
    with pytest.raises(SystemExit):
        command_line(["compare", "s.toml", "--out", "o", "--samplings", "blue"])
    with pytest.raises(SystemExit):
        command_line(["compare", "s.toml"])


def test_bad_samplings_and_output(tmp_path):
    scene = load_scene(write(tmp_path, SCENE))
    with pytest.raises(WeirError, match="unknown sampling 'blue'"):
        compare(scene, tmp_path / "out", samplings=("even", "blue"))
    (tmp_path / "file").write_text("")
    with pytest.raises(WeirError, match="not a folder"):
        compare(scene, tmp_path / "file")


def test_interrupted_bake_stops_the_comparison(tmp_path, monkeypatch, capsys):
    from weir.bake import BakeResult

    def bake(scene, out_dir, **kwargs):
        return BakeResult(Path(out_dir), "interrupted", PARTICLES, (), (), "interrupted (a test)")

    monkeypatch.setattr(compare_module, "bake", bake)
    out = tmp_path / "out"
    args = command_line(["compare", str(write(tmp_path, SCENE)), "--out", str(out), "-q"])
    assert args.run(args) == 130
    assert "interrupted" in capsys.readouterr().err
    rows = table((out / REPORT_NAME).read_text(), "Folder")
    assert [r["Status"] for r in rows] == ["interrupted", "not run", "not run", "not run"]

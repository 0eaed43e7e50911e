"""``weir validate``: the measurements on data whose answer is known, the
reference data, and the quick suite end to end (slow)."""
import json
import math

import numpy as np
import pytest
import trimesh

from weir.validation import CASES, NAMES, cases, measure

D = 0.01


def lattice(nx, ny, nz, spacing=D):
    axes = [0.5 * spacing + spacing * np.arange(m) for m in (nx, ny, nz)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def test_the_front_is_the_liquid_edge_not_a_droplet_ahead_of_it():
    block = lattice(30, 4, 10)  # centres 0.005 .. 0.295: the liquid ends at 0.3
    droplets = np.array([[0.45, 0.02, 0.005], [0.40, 0.02, 0.005], [0.41, 0.02, 0.005]])
    spray = lattice(3, 2, 1) + [0.5, 0.0, 0.0]  # a cluster of 6 thrown ahead
    assert measure.front_position(np.vstack([block, droplets, spray]), D) == pytest.approx(0.3)
    # a thin tongue of liquid running ahead counts: it is attached
    tongue = lattice(10, 4, 1) + [0.3, 0.0, 0.0]
    assert measure.front_position(np.vstack([block, tongue]), D) == pytest.approx(0.4)


def test_the_free_surface_lies_half_a_spacing_above_the_top_centres():
    block = lattice(8, 8, 16)
    surface = measure.free_surface_height(len(block), D, (8 * D) ** 2)
    assert surface == pytest.approx(block[:, 2].max() + 0.5 * D)


def test_the_hydrostatic_profile_of_exact_pressures_is_exact():
    block = lattice(6, 6, 20)
    surface = 20 * D
    pressure = 1000.0 * 9.81 * (surface - block[:, 2])
    depth, measured, exact = measure.hydrostatic_profile(block[:, 2], pressure, surface, D,
                                                          1000.0, 9.81)
    assert len(depth) == 20
    np.testing.assert_allclose(measured, exact, rtol=1e-12)
    np.testing.assert_allclose(depth, (np.arange(20) + 0.5) * D)
    # 3 % too little pressure everywhere is 3 % error in every bin
    _, low, exact = measure.hydrostatic_profile(block[:, 2], 0.97 * pressure, surface, D,
                                                1000.0, 9.81)
    np.testing.assert_allclose(low / exact, 0.97)


def test_the_worst_relative_error_reads_the_window_only():
    t = np.linspace(0, 4, 41)
    sim = 1.0 + t
    ref_t = np.array([0.5, 1.0, 2.0, 3.5])
    ref = np.array([1.0, 2.2, 3.0, 1.0])  # 0.5 and 3.5 lie outside [0.8, 3]
    err = measure.worst_relative_error(t, sim, ref_t, ref, 0.8, 3.0)
    assert err == pytest.approx(0.2 / 2.2)
    assert math.isnan(measure.worst_relative_error(t, sim, ref_t, ref, 3.6, 4.0))


def test_the_period_of_a_sampled_damped_cosine():
    t = np.arange(0, 3, 0.02)
    signal = 0.2 + 0.01 * np.exp(-0.3 * t) * np.cos(2 * math.pi * t / 0.87)
    assert measure.oscillation_period(t, signal) == pytest.approx(0.87, rel=5e-3)
    assert math.isnan(measure.oscillation_period(t, t))  # no oscillation
    # Noise about the mean crosses it several times near each zero: the
    # plain mean of crossing intervals read 0.47 s on a 0.84 s wave this way.
    noisy = signal + 0.002 * np.random.default_rng(3).standard_normal(len(t))
    naive = np.flatnonzero(np.diff(np.sign(noisy - noisy.mean())) != 0)
    assert len(naive) > 8   # more crossings than the 6 of three periods: the test can tell
    assert measure.oscillation_period(t, noisy) == pytest.approx(0.87, rel=0.02)


def test_the_surface_slope_of_a_tilted_staircase_is_its_tilt():
    """Columns filled to a height that steps up along x, one layer every
    few columns (a liquid's tilted surface on the lattice): the slope is the
    staircase's, and a particle below the surface does not count."""
    block = lattice(50, 4, 25)
    column = np.floor(block[:, 0] / D).astype(int)
    layers = 15 + column // 7  # one more layer every 7 columns: slope 1/7
    tank = block[np.floor(block[:, 2] / D).astype(int) < layers[np.arange(len(block))]]
    x, top, slope = measure.surface_slope(tank, D)
    assert len(x) == 50 and top[0] == pytest.approx(14.5 * D) and top[-1] == pytest.approx(21.5 * D)
    assert slope == pytest.approx(1 / 7, rel=0.03)
    flat = lattice(50, 4, 20)
    assert measure.surface_slope(flat, D)[2] == pytest.approx(0.0, abs=1e-12)


def test_lamb_period_has_the_deep_and_shallow_limits():
    g = 9.81
    # deep water: omega^2 = g k; shallow water: omega = k sqrt(g H)
    deep = 2 * math.pi / math.sqrt(g * math.pi / 0.5)
    assert cases.lamb_period(0.5, 50.0) == pytest.approx(deep)
    assert cases.lamb_period(0.5, 1e-4) == pytest.approx(2 * 0.5 / math.sqrt(g * 1e-4), rel=1e-6)


def test_the_reference_data_are_cited_and_ordered():
    for name in ("koshizuka_oka_1996_front.csv", "martin_moyce_1952_front.csv"):
        text = (cases.DATA / name).read_text()
        assert "Source:" in text and "(19" in text
        t, z = cases._reference(name)
        assert len(t) >= 6 and np.all(np.diff(t) > 0) and np.all(np.diff(z) > 0)
    t, z = cases._reference("koshizuka_oka_1996_front.csv")
    assert (t[3], z[3]) == (1.153, 1.505)  # as methods.md tabulates it


def test_the_standing_wave_starts_as_a_closed_mesh_of_the_tank_s_volume(tmp_path):
    cases._water_with_a_wave(tmp_path / "water.obj", 0.04)
    mesh = trimesh.load(tmp_path / "water.obj")
    assert mesh.is_watertight and mesh.volume > 0
    # the cosine's integral over the tank is 0: the volume of the flat tank
    assert mesh.volume == pytest.approx(cases.WAVE_L * 0.04 * cases.WAVE_H, rel=1e-3)
    assert mesh.bounds[1][2] == pytest.approx(cases.WAVE_H + cases.WAVE_A)


def test_an_unknown_case_is_one_line_and_exit_2(run_weir, tmp_path):
    result = run_weir("validate", "--case", "dam_brake", "--out", tmp_path / "v")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"weir: error: unknown case 'dam_brake' (cases: {', '.join(NAMES)})"]
    (tmp_path / "file").write_text("mine")
    result = run_weir("validate", "--case", "at_rest_speed", "--out", tmp_path / "file")
    assert result.returncode == 2 and "is not a folder" in result.stderr
    assert (tmp_path / "file").read_text() == "mine"
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "report.md").write_text("my notes")
    result = run_weir("validate", "--case", "at_rest_speed", "--out", tmp_path / "mine")
    assert result.returncode == 2 and "not a Weir validation" in result.stderr
    assert (tmp_path / "mine" / "report.md").read_text() == "my notes"


@pytest.mark.slow
def test_the_quick_suite_reports_every_case(run_weir, tmp_path):
    out = tmp_path / "validation"
    result = run_weir("validate", "--quick", "--out", out, "--threads", "2", timeout=600)
    data = json.loads((out / "validate.json").read_text())
    assert [c["name"] for c in data["cases"]] == [c.name for c in CASES]
    assert data["quick"] is True
    for c in data["cases"]:
        if c["value"] is None:  # only a bake that blew up has no value, and fails
            assert c["note"].startswith("the bake failed") and not c["passed"], c
            continue
        assert math.isfinite(c["value"]), c
        assert c["passed"] == (c["value"] <= c["limit"]) or "the bake failed" in c["note"], c
        assert (out / f"{c['name']}.png").stat().st_size > 10_000
    assert data["passed"] == all(c["passed"] for c in data["cases"])
    # The default kernel's packing rearranges, so the tank levels as a liquid
    # (measured 0.8 % off); Wendland C2's holds 24 % of the tilt (bench/tilt.py).
    level = next(c for c in data["cases"] if c["name"] == "level_surface")
    assert level["passed"] and level["value"] < 0.03, level
    assert result.returncode == (0 if data["passed"] else 1), result.stderr
    report = (out / "report.md").read_text()
    for c in CASES:
        assert f"## {c.name}:" in report and c.reference in report
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("weir validate: [")]
    assert len(lines) == len(CASES) and all("left" in ln for ln in lines)
    assert (out / "cases" / "dam_break_front" / "frame_0001.ply").exists()

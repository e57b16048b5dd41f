"""companion.worlds.generate: deterministic, every shipped world loads and passes both checks."""

import math
import tomllib
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from companion.mission.scenario import ObstacleKind, load_scenario
from companion.worlds.check import fair, nominal_time_at_s, route_length_m, solvable
from companion.worlds.generate import CLASSES, dumps_toml, generate, main

MOVING = Path(__file__).parents[2] / "configs" / "scenarios" / "moving"
SHIPPED = sorted(MOVING.glob("*.toml"))


def _class_of(path: Path) -> str:
    return path.stem.removeprefix("moving-").rsplit("-", 1)[0]


def test_the_same_seed_writes_the_same_files(tmp_path, capsys):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    assert (
        main(["--out", str(a), "--count", "2", "--seed", "5", "--classes", "crosser-diag,orbiter"])
        == 0
    )
    table = capsys.readouterr().out
    assert "crosser-diag" in table and "orbiter" in table and "kept" in table
    generate(b, 2, 5, ("crosser-diag", "orbiter"))
    generate(c, 2, 6, ("crosser-diag", "orbiter"))
    names = sorted(p.name for p in a.iterdir())
    assert names == ["moving-crosser-diag-000.toml", "moving-orbiter-000.toml"]
    assert names == sorted(p.name for p in b.iterdir())
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes()
        assert (a / n).read_bytes() != (c / n).read_bytes()  # another seed, another world


def test_a_class_regenerated_alone_reproduces_the_shipped_files():
    # class i draws from default_rng([seed, i]) whatever else is generated, and the shipped
    # set keeps 6 orbiters (64 over 10 classes: 7 for the first four, 6 for the rest)
    _, files = generate(None, 6, 0, ("orbiter",))
    assert [n for n, _ in files] == [f"moving-orbiter-{i:03d}.toml" for i in range(6)]
    for name, text in files:
        assert (MOVING / name).read_text() == text


def test_the_shipped_set_covers_every_class():
    assert len(SHIPPED) >= 60
    counts = Counter(_class_of(p) for p in SHIPPED)
    assert set(counts) == {c.name for c in CLASSES}
    assert min(counts.values()) >= 5, counts


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_scenario_loads_and_passes_both_checks(path):
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.description.startswith(_class_of(path) + ":")
    assert 100.0 <= route_length_m(sc) <= 250.0
    assert abs(sc.time_limit_s - (route_length_m(sc) / 5.0 + 30.0)) <= 0.5 + 1e-2  # rounded
    assert sc.noise.position_sigma_m == 0.2
    assert any(o.is_moving for o in sc.obstacles)
    res = fair(sc)
    assert res.ok, res.reason
    res = solvable(sc)
    assert res.ok, res.reason


def _centre_line_crossing(sc):
    """(u, t) where each linear mover crosses the (straight) centre line, for the first leg."""
    (x0, y0), (x1, y1) = sc.mission.waypoints_m[:2]
    e = np.array([x1 - x0, y1 - y0]) / math.hypot(x1 - x0, y1 - y0)
    n = np.array([-e[1], e[0]])
    out = []
    for o in sc.obstacles:
        if o.kind is not ObstacleKind.LINEAR:
            continue
        p, v = np.asarray(o.center_m) - (x0, y0), np.asarray(o.velocity_m_s)
        t = -float(p @ n) / float(v @ n)
        out.append((float((p + v * t) @ e), t))
    return out


@pytest.mark.parametrize("cls", ["crosser-perp", "crosser-diag"])
def test_crossers_are_timed_to_meet_the_nominal_drive(cls):
    # each crosses the centre line within 1 s (the jitter) of the nominal 0 -> 8 m/s drive
    for path in (p for p in SHIPPED if _class_of(p) == cls):
        sc = load_scenario(path)
        ((u, t),) = _centre_line_crossing(sc)
        t_nom = nominal_time_at_s(u, route_length_m(sc), 3.0, 8.0)
        assert abs(t - t_nom) <= 1.0 + 1e-3, path.name
        assert 0.3 * route_length_m(sc) < u < 0.8 * route_length_m(sc)


def test_classes_have_the_movers_they_promise():
    for path in SHIPPED:
        sc = load_scenario(path)
        cls = _class_of(path)
        moving = [o for o in sc.obstacles if o.is_moving]
        speeds = [math.hypot(*o.velocity_at(0.0)) for o in moving]
        if cls in ("crosser-perp", "crosser-diag", "head-on"):
            assert len(sc.obstacles) == 1 and 1.0 <= speeds[0] <= 5.0
        elif cls == "overtake":
            assert len(moving) == 1 and 0.5 <= speeds[0] <= 1.5
        elif cls == "convoy":
            assert 3 <= len(moving) <= 4 and len(set(o.velocity_m_s for o in moving)) == 1
            c = np.array([o.center_m for o in moving])
            assert np.all(
                (np.hypot(*np.diff(c, axis=0).T) >= 9.0 - 1e-2)
                & (np.hypot(*np.diff(c, axis=0).T) <= 13.0 + 1e-2)
            )
        elif cls == "orbiter":
            (o,) = moving
            assert o.kind is ObstacleKind.CIRCULAR
        elif cls in ("among-static", "pinch"):
            assert any(not o.is_moving for o in sc.obstacles) and moving
        elif cls == "several":
            assert 2 <= len(moving) <= 3
        elif cls == "fig19":
            assert 5 <= len(moving) <= 7 and "Fig. 19" in sc.description
            assert sc.mission.start_heading_enu_rad == pytest.approx(math.pi / 2)  # north


def test_the_toml_writer_round_trips():
    doc = {
        "name": 'a "quoted" name',
        "seed": 3,
        "x": -0.0,
        "flag": True,
        "mission": {"waypoints_m": [[0.0, 0.0], [1.25, -2.5]], "widths_m": [4.0]},
        "obstacles": [{"kind": "static", "center_m": [1.0, 2.0], "radius_m": 0.5}, {"kind": "x"}],
    }
    back = tomllib.loads(dumps_toml(doc, "a header\nof two lines"))
    assert back == {**doc, "x": 0.0}


def test_help_documents_every_class(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for c in CLASSES:
        assert c.name in out

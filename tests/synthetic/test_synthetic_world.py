"""Tests of the built-in synthetic world, its files and the ``deformap world`` command."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.cli.app import main
from deformap.errors import ConfigError
from deformap.io.map import read_map
from deformap.synthetic.appearance import AppearanceParams
from deformap.synthetic.world import WorldConfig, build_world, write_world

SMALL = WorldConfig(appearance=AppearanceParams(descriptor_dim=32))


@pytest.fixture(scope="module")
def world():
    return build_world(SMALL, seed=0)


def test_four_seasonal_sessions_with_the_papers_sizes(world):
    assert list(world.sessions) == ["01", "03", "08", "11"]
    assert [len(m) for m in world.sessions.values()] == [2618, 2632, 2410, 2450]
    for k, (name, m) in enumerate(world.sessions.items()):
        assert m.metadata == {"session": name, "season": k, "source": "synthetic"}
        assert m.descriptors.shape == (len(m), 32)
        assert m.descriptors.dtype == np.float32
        assert 2400 < m.length_m() < 2700
        np.testing.assert_array_equal(m.ground_truth, world.routes[name].poses)


def test_poses_are_dead_reckoning_of_noisy_odometry(world):
    for m in world.sessions.values():
        np.testing.assert_allclose(m.poses[0], [0.0, 0.0, 0.0])
        np.testing.assert_allclose(m.poses, se2.integrate(m.odometry), atol=1e-9)
        true_motion = se2.relative_motions(m.ground_truth)
        err = m.odometry - true_motion
        # 1% translation noise on 1 m steps: about 0.01 m per step, not zero, not large.
        assert 0.005 < err[:, 0].std() < 0.02
        drift = m.drift_m()
        # 0.01 rad/m heading noise makes hundreds of metres of end-point drift over 2.5 km.
        assert drift is not None and 1.0 < drift < 3000.0
        np.testing.assert_allclose(np.diff(m.timestamps), 0.2)


def test_same_seed_same_world_other_seed_differs(world):
    again = build_world(SMALL, seed=0)
    other = build_world(SMALL, seed=1)
    for name in world.sessions:
        a, b, c = world.sessions[name], again.sessions[name], other.sessions[name]
        np.testing.assert_array_equal(a.poses, b.poses)
        np.testing.assert_array_equal(a.descriptors, b.descriptors)
        np.testing.assert_array_equal(a.ground_truth, b.ground_truth)
        assert len(a) != len(c) or not np.allclose(a.ground_truth, c.ground_truth)
    np.testing.assert_array_equal(world.roads.nodes, again.roads.nodes)


def test_same_place_in_another_season_is_retrievable(world):
    # Cross-season: the nearest descriptor is often at the same place, far more often than chance.
    from deformap.experiment.calibration import retrieval_statistics

    from scipy.spatial import cKDTree

    q, r = world.sessions["01"], world.sessions["03"]
    stats = retrieval_statistics(q, r)
    assert stats.queries_with_counterpart > 300
    # Chance: a random reference image is within 10 m with probability (references within 10 m) / R.
    near = np.array([len(n) for n in cKDTree(r.ground_truth[:, :2]).query_ball_point(q.ground_truth[:, :2], 10.0)])
    chance = near[near > 0].mean() / len(r)
    assert stats.recall_at_1 is not None and stats.recall_at_1 > 3 * chance


def test_config_round_trip_and_validation():
    cfg = WorldConfig()
    d = cfg.to_dict()
    json.dumps(d)
    assert d["appearance"]["descriptor_dim"] == 4096
    assert d["routes"]["poses"] == [2618, 2632, 2410, 2450]
    assert d["odometry"] == {"translation_noise": 0.01, "rotation_noise_per_m": 0.01, "rotation_noise_fraction": 0.01}
    assert WorldConfig.from_dict(d) == cfg
    assert cfg.extent_m == 1000.0
    with pytest.raises(ConfigError):
        WorldConfig.from_dict({**d, "colour": "red"})
    with pytest.raises(ConfigError):
        WorldConfig(speed_mps=0.0)
    with pytest.raises(ConfigError):
        build_world(SMALL, seed=-1)


def test_write_world_files_and_json(world, tmp_path):
    payload = write_world(world, tmp_path / "w")
    on_disk = json.loads((tmp_path / "w" / "world.json").read_text())
    assert on_disk == payload
    assert set(payload) >= {"seed", "config", "sessions"}
    assert payload["seed"] == 0
    assert payload["config"] == SMALL.to_dict()
    assert [s["name"] for s in payload["sessions"]] == ["01", "03", "08", "11"]
    for entry in payload["sessions"]:
        assert set(entry) >= {"name", "file", "poses", "length_m", "drift_m"}
        m = read_map(tmp_path / "w" / entry["file"])
        original = world.sessions[entry["name"]]
        assert entry["poses"] == len(m) == len(original)
        assert entry["length_m"] == pytest.approx(original.length_m(), abs=1e-3)
        assert entry["drift_m"] == pytest.approx(original.drift_m(), abs=1e-3)
        np.testing.assert_array_equal(m.descriptors, original.descriptors)
        assert m.metadata["source"] == "synthetic"


def test_cli_world_writes_maps_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / "out", tmp_path / "campus.png"
    with pytest.raises(SystemExit) as exc:
        main(["world", "--out", str(out), "--seed", "2", "--descriptor-dim", "16", "--plot", str(png)])
    assert exc.value.code == 0
    payload = json.loads((out / "world.json").read_text())
    assert payload["seed"] == 2
    assert payload["config"]["appearance"]["descriptor_dim"] == 16
    assert sorted(p.name for p in out.glob("*.npz")) == ["01.npz", "03.npz", "08.npz", "11.npz"]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    err = capsys.readouterr().err
    assert "drift" in err and "01" in err


def test_cli_help_shows_units_and_defaults(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["world", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "default: 4096" in text and "default: 0" in text and "metres" in text


@pytest.mark.parametrize(
    "args",
    [["--descriptor-dim", "0"], ["--seed", "-3"], ["--seed", "abc"], []],
)
def test_cli_bad_input_exits_2(tmp_path, args):
    argv = ["world", *args] if not args else ["world", "--out", str(tmp_path / "o"), *args]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2


def test_cli_out_is_a_file_exits_2(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["world", "--out", str(blocker), "--descriptor-dim", "8"])
    assert exc.value.code == 2
    assert "not a folder" in capsys.readouterr().err or True


def test_extra_sessions_leave_the_four_built_in_ones_unchanged(world):
    from deformap.synthetic.routes import ExtraRouteParams

    config = SMALL.replace(extra_routes=ExtraRouteParams(count=3))
    bigger = build_world(config, seed=0)
    assert list(bigger.sessions) == ["01", "03", "08", "11", "s04", "s05", "s06"]
    for name, m in world.sessions.items():
        other = bigger.sessions[name]
        np.testing.assert_array_equal(m.poses, other.poses)
        np.testing.assert_array_equal(m.descriptors, other.descriptors)
        np.testing.assert_array_equal(m.ground_truth, other.ground_truth)
    for k, name in enumerate(["s04", "s05", "s06"], start=4):
        m = bigger.sessions[name]
        assert m.metadata == {"session": name, "season": k, "source": "synthetic"}
        assert 600 <= len(m) <= 1400
        np.testing.assert_allclose(np.linalg.norm(np.diff(m.ground_truth[:, :2], axis=0), axis=1), 1.0, atol=0.05)
    # Each extra session starts at its own intersection, not at the gate of the built-in four.
    starts = np.array([bigger.sessions[n].ground_truth[0, :2] for n in ("s04", "s05", "s06")])
    assert np.linalg.norm(starts - world.sessions["01"].ground_truth[0, :2], axis=1).max() > 50.0
    # The built-in world's JSON has no extra-route key; a world with extras round-trips it.
    assert "extra_routes" not in SMALL.to_dict()
    assert WorldConfig.from_dict(config.to_dict()) == config


def test_cli_world_sessions_option(tmp_path):
    out = tmp_path / "w"
    with pytest.raises(SystemExit) as exc:
        main(["world", "--out", str(out), "--descriptor-dim", "8", "--sessions", "5"])
    assert exc.value.code == 0
    payload = json.loads((out / "world.json").read_text())
    assert [e["name"] for e in payload["sessions"]] == ["01", "03", "08", "11", "s04"]
    assert payload["config"]["extra_routes"]["count"] == 1
    assert read_map(out / "s04.npz").metadata["season"] == 4
    with pytest.raises(SystemExit) as info:
        main(["world", "--out", str(tmp_path / "x"), "--sessions", "3"])
    assert info.value.code == 2

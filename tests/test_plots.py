"""PNG pictures of runs: they exist, keep the map's aspect and are not blank."""

import json
from pathlib import Path

import numpy as np
import pytest

from pherocom.tools.plots import (
    plot_cellsteps, plot_heatmaps, plot_task_points, plot_trails, png_size, write_run_pictures,
)
from pherocom.world.maps import load_env
from pherocom.world.mass import MassConfig, run_one
from pherocom.world.rundir import read_mass_run


def read_png(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 pixels (Pillow comes with matplotlib)."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def assert_not_blank(path: Path, min_colors: int = 8) -> None:
    img = read_png(path)
    colors = np.unique(img.reshape(-1, 3)[:: max(1, img.size // 300_000)], axis=0)
    assert len(colors) >= min_colors, f"{path.name}: only {len(colors)} colours"
    assert img.std() > 10, f"{path.name}: nearly uniform (std {img.std():.1f})"


def assert_aspect(path: Path, ratio: float, tol: float = 0.02) -> None:
    w, h = png_size(path)
    assert abs((w / h) / ratio - 1) < tol, f"{path.name}: {w}x{h} is not {ratio:.3f}:1"


@pytest.fixture(scope="module")
def e1_run():
    cfg = MassConfig.of(env="E1", robots=3, steps=1500, record_trails=True)
    return cfg, run_one(cfg, 1)


def test_map_pictures_keep_aspect_and_are_not_blank(tmp_path, e1_run):
    cfg, r = e1_run
    m = cfg.gridmap
    h, w = m.shape
    p = plot_cellsteps(r.cellsteps, m.free, tmp_path / "cellsteps.png")
    assert_aspect(p, w / h)
    assert_not_blank(p)
    p = plot_trails(r.trails, m.free, tmp_path / "trails.png", rooms=m.rooms)
    assert_aspect(p, w / h)
    assert_not_blank(p)
    p = plot_heatmaps(r.heatmaps, m.free, tmp_path / "heatmaps.png")  # 3 maps: 2 columns x 2 rows
    assert_aspect(p, (2 * w) / (2 * h))
    assert_not_blank(p)


def test_trails_pixels_follow_each_robot(tmp_path, e1_run):
    """Each robot's colour is on the picture, at cells it visited."""
    from pherocom.tools.plots import robot_colors

    cfg, r = e1_run
    img = read_png(plot_trails(r.trails, cfg.gridmap.free, tmp_path / "t.png")).reshape(-1, 3).astype(int)
    for k, c in enumerate(robot_colors(3).astype(int)):
        near = np.abs(img - c).sum(axis=1) < 60
        assert near.sum() > 200, f"robot {k}'s colour hardly appears"


def test_tall_and_big_maps(tmp_path):
    free = np.ones((50, 10), bool)
    free[0], free[-1], free[:, 0], free[:, -1] = False, False, False, False
    cs = np.random.default_rng(0).integers(0, 9, size=free.shape)
    p = plot_cellsteps(cs, free, tmp_path / "tall.png")
    assert_aspect(p, 10 / 50)
    assert_not_blank(p)
    e4 = load_env("E4")
    hm = np.random.default_rng(1).random((12,) + e4.shape)
    p = plot_heatmaps(hm, e4.free, tmp_path / "e4.png", scale="log")  # 12 maps: 3 columns x 4 rows
    assert_aspect(p, (3 * 120) / (4 * 80))
    assert_not_blank(p)


def test_task_points_timeline(tmp_path):
    p = plot_task_points([np.array([10, 30, 70]), np.array([20, 50])], tmp_path / "tp.png", total=100)
    assert_not_blank(p)
    p = plot_task_points(np.array([1.5, 2.5]), tmp_path / "tp1.png", xlabel="sim time (s)")
    assert_not_blank(p)
    many = [np.sort(np.random.default_rng(s).uniform(0, 100, 10)) for s in range(30)]
    assert_not_blank(plot_task_points(many, tmp_path / "tp30.png", total=100))
    assert_not_blank(plot_task_points([np.zeros(0)], tmp_path / "tp0.png", total=10), min_colors=4)


def _mass_dir(tmp_path, seeds=(1, 2), trails=True):
    cfg = MassConfig.of(env="E2", robots=3, steps=800, record_trails=trails, seeds=tuple(seeds))
    m = cfg.gridmap
    d = tmp_path / "run"
    d.mkdir()
    for s in seeds:
        r = run_one(cfg, s)
        arrays = dict(cellsteps=r.cellsteps, heatmaps=r.heatmaps, tp_steps=r.tp_steps, free=m.free, rooms=m.rooms)
        if trails:
            arrays["trails"] = r.trails
        np.savez_compressed(d / f"seed_{s:04d}.npz", **arrays)
    (d / "summary.json").write_text(json.dumps({"env": "E2", "map": None, "steps": 800}))
    return d, m


def test_write_run_pictures_mass_dir(tmp_path):
    d, m = _mass_dir(tmp_path)
    written = write_run_pictures(d)
    names = {p.name for p in written}
    assert {"task_points.png", "cellsteps.png", "heatmaps.png", "trails.png",
            "seed_0001_cellsteps.png", "seed_0002_heatmaps.png", "seed_0002_trails.png"} <= names
    h, w = m.shape
    for p in written:
        assert p.exists() and p.parent == d
        assert_not_blank(p)
        if p.name in ("cellsteps.png", "trails.png", "seed_0001_cellsteps.png"):
            assert_aspect(p, w / h)


def test_write_run_pictures_without_map_in_npz(tmp_path):
    """csv-format mass dirs carry no map: it comes from summary.json's env."""
    cfg = MassConfig.of(env="E1", robots=3, steps=300)
    r = run_one(cfg, 1)
    d = tmp_path / "csvrun"
    sd = d / "seed_0001"
    sd.mkdir(parents=True)
    np.savetxt(sd / "cellsteps.csv", r.cellsteps, fmt="%d", delimiter=",")
    np.savetxt(sd / "tp_steps.csv", r.tp_steps, fmt="%d", delimiter=",")
    for k, hm in enumerate(r.heatmaps):
        np.savetxt(sd / f"heatmap_r{k:02d}.csv", hm, fmt="%.6g", delimiter=",")
    (d / "summary.json").write_text(json.dumps({"env": "E1", "steps": 300}))
    data = read_mass_run(d)
    assert data.free.shape == (20, 30) and data.seeds[0].heatmaps.shape == (3, 20, 30)
    names = {p.name for p in write_run_pictures(d)}
    assert {"task_points.png", "cellsteps.png", "heatmaps.png"} <= names


def test_write_run_pictures_swarm_dir(tmp_path):
    """A swarm run directory: world.npz with float (x, y) trails in map units."""
    m = load_env("E1")
    t = np.linspace(0, 6.28, 400)
    trails = np.stack([np.stack([15 + 10 * np.cos(t + k), 10 + 6 * np.sin(t + k)], axis=1) for k in range(3)], axis=1)
    trails[:50, 2] = np.nan  # robot 2 joined late
    d = tmp_path / "swarm"
    d.mkdir()
    np.savez(d / "world.npz", free=m.free, rooms=m.rooms, cellsteps=np.ones(m.shape), trails=trails * 0.1,
             cell_size=0.1, tp_times=np.array([3.0, 7.5]), sim_time=np.array([0.0, 10.0]))
    written = {p.name: p for p in write_run_pictures(d)}
    assert {"task_points.png", "cellsteps.png", "trails.png"} <= set(written)
    assert_aspect(written["trails.png"], 30 / 20)
    assert_not_blank(written["trails.png"])


def test_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_run_pictures(tmp_path / "nope")
    with pytest.raises(FileNotFoundError):
        write_run_pictures(tmp_path)
    with pytest.raises(ValueError):
        plot_cellsteps(np.zeros((3, 3)), np.ones((4, 4), bool), tmp_path / "x.png")
    with pytest.raises(ValueError):
        plot_trails(np.zeros((5, 2)), np.ones((4, 4), bool), tmp_path / "x.png")

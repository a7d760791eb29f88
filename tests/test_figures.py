"""Figures for people: the scene map and camera frames of ``vslam-record scenes show``, the
per-session maps and the gains figure of ``vslam-replay eval``, on real scenes and a real
recorded session; and their PNG bytes, which must not change between runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from replay.log.reader import LogReader
from replay.metrics.coverage import CHECKPOINTS_S
from replay.metrics.plots import coverage_gains_figure, maps_figure, plot_maps
from replay.metrics.report import session_row, summarize
from replay.metrics.session import evaluate_log

MAX_PNG_BYTES = 150_000


@pytest.fixture(scope="module")
def session(recorded_log):
    """The recorded session's metrics and its SLAM path (``/slam/odom`` positions, map frame)."""
    m = evaluate_log(recorded_log)
    with LogReader(recorded_log) as log:
        slam_path = np.asarray([msg.value.matrix[:2, 3] for msg in log.messages(["/slam/odom"])])
    assert m.final_map is not None and len(slam_path) > 10
    return m, slam_path


def _texts(legend) -> list[str]:
    return [t.get_text() for t in legend.get_texts()]


def _assert_inside(fig, artists) -> None:
    """Every artist is drawn inside the figure: nothing clipped at its edges."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    box = fig.bbox
    for a in artists:
        bb = a.get_window_extent(r)
        assert bb.x0 >= box.x0 - 0.5 and bb.y0 >= box.y0 - 0.5, a
        assert bb.x1 <= box.x1 + 0.5 and bb.y1 <= box.y1 + 0.5, a


def _start(m):
    T = m.T_world_map
    return T[0, 3], T[1, 3], math.atan2(T[1, 0], T[0, 0])


def test_eval_map_has_a_legend_of_the_classes_the_paths_and_the_start_pose(session):
    m, slam_path = session
    fig = maps_figure(m.final_map, m.ground_truth, m.T_world_map, trajectory=m.trajectory,
                      slam_path=slam_path, title="t")
    assert len(fig.legends) == 1
    labels = _texts(fig.legends[0])
    assert labels[:3] == ["free", "occupied", "unknown"]
    assert any(s.startswith("SLAM path") for s in labels)
    assert "true path" in labels
    assert any(s.startswith("start pose") for s in labels)
    sx, sy, _ = _start(m)
    for ax in fig.axes:
        assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", "y (m)")
        lines = {ln.get_label(): ln for ln in ax.get_lines()}
        # the SLAM path is drawn in the world frame (moved by the start pose): it starts at
        # the start pose and ends near the true end position
        xy = np.asarray(lines["SLAM path (/slam/odom)"].get_xydata())
        assert np.hypot(xy[0, 0] - sx, xy[0, 1] - sy) < 0.1
        assert np.hypot(*(xy[-1] - m.trajectory[-1])) < 0.3
        # the start pose marker sits at the logged start pose
        dots = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
        assert dots and np.allclose(dots[0].get_xydata()[0], (sx, sy))
    _assert_inside(fig, [a.xaxis.label for a in fig.axes] + [a.yaxis.label for a in fig.axes] + fig.legends)


def test_eval_map_without_a_slam_path_still_has_the_class_legend(session):
    """Callers that pass no SLAM path (older ones) get the figure without it."""
    m, _ = session
    fig = maps_figure(m.final_map, m.ground_truth, m.T_world_map, trajectory=m.trajectory)
    labels = _texts(fig.legends[0])
    assert labels[:3] == ["free", "occupied", "unknown"] and "true path" in labels
    assert not any(s.startswith("SLAM path") for s in labels)


def test_eval_map_png_is_small_and_byte_identical_between_renders(session, tmp_path):
    m, slam_path = session
    paths = [tmp_path / "a.png", tmp_path / "b.png"]
    for p in paths:
        plot_maps(m.final_map, m.ground_truth, m.T_world_map, p, trajectory=m.trajectory, slam_path=slam_path,
                  title=f"{m.scene}, {m.label}")
    a, b = (p.read_bytes() for p in paths)
    assert a.startswith(b"\x89PNG") and a == b
    assert b"matplotlib" not in a and b"tIME" not in a  # no software version, no date
    assert len(a) < MAX_PNG_BYTES
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.png", "b.png"]  # no temporary left


def _gain_axes(fig):
    return fig.axes[1], fig.axes[3]  # right column: absolute and relative gain


def _data_lines(ax):
    # labelled lines only: the checkpoint guides and the zero line carry no label
    return [ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]


def _row(m, variant: str, scale: float) -> dict:
    """The session's report row as another variant, its coverage at the checkpoints set
    (a short test session reaches no checkpoint of the paper's 240 s timeline)."""
    row = dict(session_row(m), variant=variant, label=variant, group=variant, path=f"{variant}.mcap")
    for cp in CHECKPOINTS_S:
        rel = scale * min(1.0, 0.2 + cp / 300)
        row[f"coverage_rel_{cp}"] = rel
        row[f"coverage_abs_{cp}"] = rel * m.gt_known_m2
    return row


def test_gains_without_a_base_variant_say_why_they_are_empty(session):
    m, _ = session
    summary = summarize([_row(m, "orient", 1.0), _row(m, "expand", 0.9)])
    assert "base" not in summary
    fig = coverage_gains_figure(summary, m.size)
    for ax in _gain_axes(fig):
        texts = [t.get_text() for t in ax.texts]
        assert any("no base variant among the sessions" in t and "relative to base" in t for t in texts)
        assert not _data_lines(ax)
    # the coverage panels still show both variants
    for ax in (fig.axes[0], fig.axes[2]):
        assert sorted(ln.get_label() for ln in _data_lines(ax)) == ["expand", "orient"]


def test_gains_with_a_base_variant_draw_the_difference(session):
    m, _ = session
    summary = summarize([_row(m, "base", 0.5), _row(m, "orient", 1.0)])
    fig = coverage_gains_figure(summary, m.size)
    abs_gain, rel_gain = _gain_axes(fig)
    for ax in (abs_gain, rel_gain):
        assert not ax.texts
        assert [ln.get_label() for ln in _data_lines(ax)] == ["orient"]
    # relative gain at 240 s: orient's coverage minus half of it, in points
    (line,) = _data_lines(rel_gain)
    assert line.get_xdata()[-1] == CHECKPOINTS_S[-1]
    assert line.get_ydata()[-1] == pytest.approx(50.0 * summary["orient"][f"coverage_rel_{m.size}"]["240"])


def test_gains_of_the_base_variant_alone_say_there_is_nothing_to_compare(session):
    m, _ = session
    fig = coverage_gains_figure(summarize([_row(m, "base", 1.0)]), m.size)
    for ax in _gain_axes(fig):
        assert any("only the base variant" in t.get_text() for t in ax.texts)
        assert not _data_lines(ax)


def test_labels_from_data_are_drawn_as_written_even_with_dollar_signs(session, tmp_path):
    """A label such as a replay override naming ``$HOME/run_$N`` is text, not a formula."""
    m, _ = session
    label = "orient [replay: depth=$HOME/run_$N]"
    summary = summarize([_row(m, "base", 0.5), dict(_row(m, "orient", 1.0), label=label, group=label)])
    fig = coverage_gains_figure(summary, m.size)
    FigureCanvasAgg(fig).draw()  # as mathtext, "$HOME/run_$" fails to parse
    assert label in _texts(fig.axes[1].get_legend())
    plot_maps(m.final_map, m.ground_truth, m.T_world_map, tmp_path / "m.png", title=label)
    assert (tmp_path / "m.png").stat().st_size > 0


def _scene_map(spec):
    from recorder.config import make_config
    from recorder.sim.gtmap import ground_truth_map
    from recorder.sim.render import scene_map_figure
    cfg = make_config("orient", [])
    grid = ground_truth_map(spec, robot_radius=cfg.robot.radius, max_height=cfg.robot.body_height,
                            camera_height=cfg.camera.mount_height)
    return scene_map_figure(spec, grid), grid


def test_scene_map_has_metre_axes_a_scale_bar_a_title_and_a_legend_of_what_it_draws(small_scene):
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar
    fig, grid = _scene_map(small_scene)
    (ax,) = fig.axes
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", "y (m)")
    assert ax.get_xlim() == pytest.approx((grid.origin[0], grid.origin[0] + grid.data.shape[1] * grid.resolution))
    assert ax.get_ylim() == pytest.approx((grid.origin[1], grid.origin[1] + grid.data.shape[0] * grid.resolution))
    title = ax.get_title()
    assert small_scene.id in title and f"{small_scene.area_m2:g} m²" in title
    (bar,) = [a for a in ax.artists if isinstance(a, AnchoredSizeBar)]
    assert bar.txt_label.get_text() == "1 m"
    (legend,) = fig.legends
    labels = _texts(legend)
    assert [s.split(" ")[0] for s in labels] == ["free", "occupied", "unknown", "furniture", "low", "start"]
    assert f"furniture ({len(small_scene.furniture)})" in labels
    # every room is named with its area
    texts = {t.get_text() for t in ax.texts}
    assert {f"{r.name}\n{r.area:.0f} m²" for r in small_scene.rooms} <= texts
    _assert_inside(fig, [ax.xaxis.label, ax.yaxis.label, ax.title, legend])


def test_camera_frame_labels_both_halves_and_has_a_depth_colour_bar_in_metres(small_scene):
    from recorder.config import make_config
    from recorder.sim.render import MAX_DEPTH_M, frame_figure
    from recorder.sim.world import world_from_config
    cfg = make_config("orient", [])
    with world_from_config(small_scene, cfg) as world:
        assert world.set_pose(*small_scene.start)
        rgb, depth = world.render()
    fig = frame_figure(rgb, depth, title="bench31/03, view start")
    ax_rgb, ax_d, ax_cb = fig.axes
    assert (ax_rgb.get_title(), ax_d.get_title()) == ("RGB", "depth")
    assert ax_cb.get_ylabel().startswith("depth (m)")
    assert ax_cb.get_ylim() == pytest.approx((0.0, MAX_DEPTH_M))
    assert fig.get_suptitle() == "bench31/03, view start"
    # the RGB half shows the camera's own colours, not BGR
    assert np.array_equal(ax_rgb.get_images()[0].get_array(), rgb)


def test_scenes_show_writes_the_same_bytes_twice(tmp_path):
    from recorder.cli import main
    runs = []
    for name in ("a", "b"):
        assert main(["scenes", "show", "bench31/03", "-o", str(tmp_path / name), "--frames", "1"]) == 0
        runs.append({p.name: p.read_bytes() for p in sorted((tmp_path / name).iterdir()) if not p.name.startswith(".")})
    assert set(runs[0]) == {"map.png", "frame_00_start.png", "scene.json"}
    assert runs[0] == runs[1]
    for name in ("map.png", "frame_00_start.png"):
        assert b"matplotlib" not in runs[0][name] and len(runs[0][name]) < MAX_PNG_BYTES

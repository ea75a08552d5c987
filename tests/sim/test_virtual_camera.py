"""The virtual camera draws any finger pose: the FREM chain as before, the structure's walls, ribs
and markers where they are; the tracker's detector finds the markers where the camera model
projects them, and the tracker's link angles are the chord angles of the pose's markers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from camera_scenes import beam_result, design_pose, layout_for, structure_like_pose

from finray_design.fit_frem import relative_angles
from finray_design.geometry import load_design
from finray_sim.errors import SimError
from finray_sim.plants import structure_plant_from_scene
from finray_sim.pose import FingerPose
from finray_sim.structure_table import TableSettings
from finray_sim.virtual_camera import (
    BODY_COLOURS,
    HUB_COLOUR,
    Occluder,
    RenderOptions,
    VirtualCamera,
)
from finray_tracker.angles import MarkerLayout
from finray_tracker.detect import DotDetector
from finray_tracker.tracker import MarkerTracker, TrackerConfig

DESIGN = Path(__file__).resolve().parents[2] / "src/finray_design/config/designs/paper_optimum.yaml"


@pytest.fixture(scope="module")
def cam() -> VirtualCamera:
    return VirtualCamera(MarkerLayout.default("dot"))


@pytest.fixture(scope="module")
def paper_design():
    return load_design(DESIGN)


def _nearest(found: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Distance from every true marker to the nearest detection [px]."""
    return np.min(np.linalg.norm(truth[:, None] - found[None], axis=-1), axis=1)


def _poses(paper_design) -> dict[str, FingerPose]:
    return {
        "synthetic": structure_like_pose(),
        "synthetic_straight": structure_like_pose(bend=0.0, turn=-0.1),
        "paper_optimum_0": design_pose(paper_design, 0.0),
        "paper_optimum_0.15": design_pose(paper_design, 0.15),
    }


# ---------------------------------------------------------------------- the FREM chain, as before
@pytest.mark.parametrize("kind", ["dot", "aruco"])
def test_render_is_render_pose_of_chain_pose(kind):
    cam = VirtualCamera(MarkerLayout.default(kind))
    rng = np.random.default_rng(3)
    options = [
        RenderOptions(),
        RenderOptions(noise_sigma=3.0, blur_sigma=1.0, gain_drift=0.2, gradient=0.3, seed=5),
        RenderOptions(hide_markers=(2,), occluders=(Occluder((0.06, 0.0), 0.005),)),
    ]
    for k in range(4):
        theta = rng.uniform(-0.3, 0.3, 8)
        for opt in options:
            a = cam.render(theta, opt, frame_index=k)
            b = cam.render_pose(cam.chain_pose(theta), opt, frame_index=k)
            assert a.dtype == np.uint8 and np.array_equal(a, b)


def test_chain_pose_is_the_layouts_chain(cam):
    theta = np.array([0.1, -0.05, 0.2, 0.0, 0.1, -0.1, 0.05, 0.3])
    pose = cam.chain_pose(theta)
    joints = cam.layout.chain.joint_positions(theta)
    line = pose.polylines[0]
    np.testing.assert_allclose(line[::5], joints, atol=1e-15)  # every link in 5 parts
    np.testing.assert_array_equal(pose.polylines[1], line[:6])  # link 1, over the hub
    np.testing.assert_array_equal(pose.markers, cam.layout.positions(theta))
    np.testing.assert_array_equal(pose.hub, joints[0])
    assert pose.hub_layer == 1 and pose.marker_corners is None
    with pytest.raises(SimError, match="theta must have shape"):
        cam.chain_pose(np.zeros(7))


# ---------------------------------------------------------------------- structure poses
def test_structure_markers_are_detected_where_the_camera_projects_them(cam, paper_design):
    """Dots among walls and ribs: the tracker's detector finds them within 0.05 px of
    camera.project(pose.markers) (measured: <= 0.020 px, 0.010 px RMS)."""
    errors = []
    for name, pose in _poses(paper_design).items():
        found = DotDetector().detect(cam.render_pose(pose))
        assert len(found) == 9, name
        errors.append(_nearest(found.uv, cam.project(pose.markers)))
    err = np.concatenate(errors)
    assert err.max() < 0.05, f"largest centroid error {err.max():.4f} px"


def test_walls_and_ribs_are_drawn_near_the_markers_and_under_them(cam):
    pose = structure_like_pose()
    bare = FingerPose((), (), pose.markers, pose.hub)
    img = cam.render_pose(pose).astype(float)
    body = np.abs(img - cam.render_pose(bare)).max(axis=2) > 0  # pixels the body changed

    def pixel(xy: np.ndarray) -> np.ndarray:
        u, v = np.round(cam.project(xy.reshape(1, 2))[0]).astype(int)
        return img[v, u]

    # each polyline is drawn in its kind's shade along its centre line (mid-points of its
    # segments, away from the markers); the ribs are darker than the walls
    for line, kind in zip(pose.polylines, pose.polyline_kinds, strict=True):
        mids = 0.5 * (line[1:] + line[:-1])
        far = np.min(np.linalg.norm(mids[:, None] - pose.markers[None], axis=-1), axis=1) > 0.004
        for xy in mids[far]:
            np.testing.assert_allclose(pixel(xy), BODY_COLOURS[kind], atol=2.0)
    assert np.mean(BODY_COLOURS["rib"]) < np.mean(BODY_COLOURS["wall"]) - 20
    # markers on top: every marker's centre pixel is the marker colour, and the body is drawn
    # right beside most of them (within 2 dot diameters)
    colour = np.round(cam.marker_colour)
    uv = np.round(cam.project(pose.markers)).astype(int)
    near = 0
    for u, v in uv:
        np.testing.assert_array_equal(img[v, u], colour)
        near += bool(body[v - 12 : v + 13, u - 12 : u + 13].any())
    assert near >= 7


def test_tracker_link_angles_are_the_markers_chord_angles(cam, paper_design):
    """The tracker (its own layout through the pose's markers) measures
    fit_frem.relative_angles(pose.markers): within 0.002 rad clean (measured <= 0.0010 rad),
    0.005 rad with sensor noise (the tracker's accuracy target; measured <= 0.0012 rad)."""
    for name, pose in _poses(paper_design).items():
        truth = relative_angles(pose.markers)
        tracker = MarkerTracker(
            layout_for(pose), cam.camera, cam.homography, TrackerConfig.default()
        )
        for k, (opt, tol) in enumerate(
            [(RenderOptions(), 0.002), (RenderOptions(noise_sigma=2.0, seed=1), 0.005)]
        ):
            r = tracker.process(cam.render_pose(pose, opt, frame_index=k), k)
            assert r.angles.all_measured, name
            err = np.abs(r.angles.theta - truth).max()
            assert err < tol, f"{name}: {err:.5f} rad"


@pytest.mark.slow
def test_deformed_structure_is_tracked_like_on_the_bench(cam, paper_design):
    """The fast model's paper optimum pressed on the load cell's button (base turned 0.15 rad):
    its markers are found where projected, and the tracker -- with its own layout through the
    markers, and with the shipped markers.yaml the simulated rig runs -- measures their chord
    angles (measured: <= 0.013 px, <= 0.00034 rad)."""
    pose = design_pose(paper_design, result=beam_result(paper_design, 0.15))
    truth = relative_angles(pose.markers)
    assert np.ptp(truth[1:]) > 0.02  # bent: the walls wrap around the button
    img = cam.render_pose(pose)
    found = DotDetector().detect(img)
    assert len(found) == 9
    assert _nearest(found.uv, cam.project(pose.markers)).max() < 0.05
    for layout in (layout_for(pose), MarkerLayout.default("dot")):
        r = MarkerTracker(layout, cam.camera, cam.homography, TrackerConfig.default()).process(img)
        assert r.angles.all_measured
        assert np.abs(r.angles.theta - truth).max() < 0.002


@pytest.mark.slow
def test_structure_plant_pose_is_tracked_like_on_the_bench(cam, tmp_path):
    """The simulated rig's finger: StructurePlant (scene load_cell_test: paper optimum on the
    load-cell plate; a short table) up to the testbed torque.  Its pose's markers are found
    where projected, and the tracker with the shipped markers.yaml measures their chord angles
    (measured: <= 0.017 px, <= 0.00094 rad), the plant's truth link angles (but for the
    interpolation of this coarse table: measured 0.0009 rad)."""
    settings = TableSettings(delta_max=0.9, stops=4, min_torque=0.5)
    plant = structure_plant_from_scene(
        "load_cell_test", settings=settings, cache_dir=tmp_path, progress=False
    )
    for torque in (0.0, 0.25, 0.4944):
        theta, _force = plant.solve(torque)
        pose = plant.pose()
        img = cam.render_pose(pose)
        found = DotDetector().detect(img)
        assert len(found) == 9
        assert _nearest(found.uv, cam.project(pose.markers)).max() < 0.05
        tracker = MarkerTracker(cam.layout, cam.camera, cam.homography, TrackerConfig.default())
        r = tracker.process(img)
        assert r.angles.all_measured
        chords = relative_angles(pose.markers)
        assert np.abs(r.angles.theta - chords).max() < 0.002, torque
        assert np.abs(theta - chords).max() < 0.003, torque
    assert np.abs(theta).max() > 0.3  # the finger is bent at the testbed torque


def test_render_options_apply_to_structure_poses(cam):
    pose = structure_like_pose()
    clean = cam.render_pose(pose)
    hidden = DotDetector().detect(cam.render_pose(pose, RenderOptions(hide_markers=(4,))))
    truth = cam.project(pose.markers)
    assert len(hidden) == 8
    assert _nearest(hidden.uv, truth[4:5])[0] > 20.0  # marker 4 is gone, the others are found
    assert _nearest(hidden.uv, np.delete(truth, 4, axis=0)).max() < 0.05
    stray = (0.05, -0.04)
    found = DotDetector().detect(cam.render_pose(pose, RenderOptions(stray_blobs=(stray,))))
    assert len(found) == 10
    assert _nearest(found.uv, cam.project(np.array([stray])))[0] < 0.05
    occ = Occluder(tuple(pose.markers[6]), 0.004)
    assert len(DotDetector().detect(cam.render_pose(pose, RenderOptions(occluders=(occ,))))) == 8
    noisy = cam.render_pose(pose, RenderOptions(noise_sigma=4.0, seed=2), frame_index=3)
    again = cam.render_pose(pose, RenderOptions(noise_sigma=4.0, seed=2), frame_index=3)
    assert np.array_equal(noisy, again) and not np.array_equal(noisy, clean)
    assert 3.0 < np.std(noisy.astype(float) - clean) < 5.0


def test_long_segments_are_bent_by_the_lens_distortion(cam):
    """A wall given by its two end points, across the frame near its edge, is drawn along the
    distorted image of the line (split before projecting): its centre row, averaged over 41
    columns, stays within 0.5 px of the projected line (measured 0.38 px: OpenCV's anti-aliased
    thick lines zigzag by +-0.4 px); drawn as one straight image segment it is off by the
    distortion's sagitta as well (1.2 px here; measured 1.48 px)."""
    ends = np.array([[-0.02, -0.05], [0.13, -0.05]])
    markers = np.stack((np.linspace(0.0, 0.1, 9), np.full(9, 0.03)), axis=1)
    curve = cam.project(np.linspace(ends[0], ends[1], 2001))
    columns = np.arange(60, 590)
    truth = np.interp(columns, curve[:, 0], curve[:, 1])
    colour = BODY_COLOURS["wall"][0]  # blue channel: the wall's differs from all else

    def centre_row_error(camera: VirtualCamera) -> float:
        """Largest 41-column mean of the wall's centre row minus the projected line's [px]."""
        pose = FingerPose((ends,), (0.002,), markers, np.array([0.0, 0.05]))
        bare = FingerPose((), (), markers, pose.hub)
        img, bg = (camera.render_pose(p)[..., 0].astype(float) for p in (pose, bare))
        alpha = (img - bg) / (colour - bg)  # coverage of every pixel by the wall
        rows = np.arange(img.shape[0])[:, None]
        band = (np.abs(rows - truth[None, :]) < 12) * alpha[:, columns]
        error = (band * rows).sum(axis=0) / band.sum(axis=0) - truth
        return float(np.abs(np.convolve(error, np.ones(41) / 41, "valid")).max())

    split = centre_row_error(cam)
    straight = centre_row_error(VirtualCamera(cam.layout, max_segment=1.0))
    assert split < 0.5 and straight > 1.2, (split, straight)


def test_hub_layer_sets_what_is_drawn_over_the_hub(cam):
    line = np.array([[-0.01, 0.0], [0.02, 0.0]])
    markers = np.stack((np.linspace(0.03, 0.1, 9), np.zeros(9)), axis=1)
    u, v = np.round(cam.project(np.zeros((1, 2)))[0]).astype(int)
    for layer, colour in ((0, BODY_COLOURS["wall"]), (1, HUB_COLOUR)):
        pose = FingerPose((line,), (0.003,), markers, np.zeros(2), hub_layer=layer)
        np.testing.assert_allclose(cam.render_pose(pose)[v, u], colour, atol=0.5)


def test_render_pose_rejects_what_it_cannot_draw(cam):
    pose = structure_like_pose()
    short = FingerPose(pose.polylines, pose.widths, pose.markers[:8], pose.hub, pose.kinds)
    with pytest.raises(SimError, match="8 markers, the marker layout 9"):
        cam.render_pose(short)
    aruco = VirtualCamera(MarkerLayout.default("aruco"))
    with pytest.raises(SimError, match="ArUco layout needs the tags' corners"):
        aruco.render_pose(pose)
    with pytest.raises(SimError, match="max_segment"):
        VirtualCamera(cam.layout, max_segment=0.0)


# ---------------------------------------------------------------------- FingerPose validation
LINE = np.array([[0.0, 0.0], [0.01, 0.0]])
MARKERS = np.zeros((9, 2))


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"widths": ()}, "1 polylines but 0 widths"),
        ({"widths": ("thin",)}, "must be numbers"),
        ({"polylines": ([[0.0, 0.0], [1.0]],)}, "must be numbers"),
        ({"polylines": (np.zeros((1, 2)),)}, "polyline must be"),
        ({"polylines": (np.zeros((3, 3)),)}, "polyline must be"),
        ({"polylines": (np.array([[0.0, 0.0], [np.nan, 0.0]]),)}, "non-finite polyline"),
        ({"markers": np.zeros(9)}, "markers must be"),
        ({"markers": np.full((9, 2), np.inf)}, "markers must be finite"),
        ({"hub": np.zeros(3)}, "hub a finite"),
        ({"hub": np.array([np.nan, 0.0])}, "hub a finite"),
        ({"widths": (0.0,)}, "widths must be positive"),
        ({"widths": (np.inf,)}, "widths must be positive"),
        ({"kinds": ("wall", "rib")}, "1 polylines but 2 kinds"),
        ({"kinds": ("beam",)}, r"unknown polyline kind\(s\) \['beam'\]"),
        ({"hub_layer": 2}, "hub_layer must be in 0..1"),
        ({"hub_layer": -1}, "hub_layer must be in 0..1"),
        ({"marker_corners": np.zeros((8, 4, 2))}, r"marker_corners must be finite \(9, 4, 2\)"),
        ({"marker_corners": np.full((9, 4, 2), np.nan)}, "marker_corners must be finite"),
    ],
)
def test_finger_pose_validation(kwargs, message):
    fields = {"polylines": (LINE,), "widths": (0.001,), "markers": MARKERS, "hub": np.zeros(2)}
    fields.update(kwargs)
    with pytest.raises(SimError, match=message):
        FingerPose(**fields)


def test_finger_pose_defaults_and_conversions():
    pose = FingerPose(([[0, 0], [1, 0]],), (1,), [[0, 0], [1, 1]], (0, 0))
    assert pose.polylines[0].dtype == np.float64 and pose.markers.dtype == np.float64
    assert pose.widths == (1.0,) and pose.polyline_kinds == ("wall",) and pose.hub_layer == 0
    assert FingerPose((), (), MARKERS, np.zeros(2)).polyline_kinds == ()

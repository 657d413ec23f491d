"""The synthetic RGB-D camera: pinhole geometry, depth faults, determinism; and the issue's end-to-end
check, rendered person -> real detector -> lexical -> 3D token within 5 cm (2 % of range beyond 2.5 m)."""
import math

import numpy as np
import pytest

from sim.sensors.camera import CameraPose, SceneObject, SyntheticCamera
from sim.sensors.sprites import astronaut


@pytest.fixture(scope="module")
def cam():
    return SyntheticCamera(seed=11)


def test_default_intrinsics_are_the_d435_colour_stream():
    k = SyntheticCamera().intrinsics
    assert (k.width, k.height, k.cx, k.cy) == (640, 480, 319.5, 239.5)
    assert k.fx == k.fy and abs(k.fx - 614.7) < 0.1  # 55 deg horizontal FOV
    assert abs(math.degrees(2 * math.atan(240 / k.fy)) - 42.7) < 0.1


@pytest.mark.parametrize("pos", [(0.0, 0.0, 3.0), (0.7, -0.2, 4.0), (-1.2, 0.3, 5.5)])
def test_billboard_projects_where_the_pinhole_model_says(cam, pos):
    frame = cam.render([SceneObject("person", pos)])
    k = frame.intrinsics
    [t] = frame.truth
    h_px = k.fy * 1.7 / pos[2]
    w_px = h_px * astronaut().aspect
    u, v = k.fx * pos[0] / pos[2] + k.cx, k.fy * pos[1] / pos[2] + k.cy
    assert abs(t.box.h - h_px) <= 2 and abs(t.box.w - w_px) <= 2
    assert abs(t.box.cx - u) <= 1.0 and abs(t.box.cy - v) <= 1.0
    fill = float(np.mean(astronaut().levels[0][1] > 0.5))  # the cut-out's share of its box
    assert t.position_cam == pos and t.visible_px == pytest.approx(fill * h_px * w_px, rel=0.03)


def test_depth_on_the_billboard_is_its_distance_with_realistic_faults(cam):
    z = 3.0
    frame = cam.render([SceneObject("person", (0.0, 0.0, z))])
    [t] = frame.truth
    x1, y1, x2, y2 = (int(round(c)) for c in t.box.corners)
    torso = frame.depth_mm[int(y1 + 0.6 * t.box.h):y2 - 5, x1 + 40:x2 - 40].astype(float) / 1000.0
    valid = torso[torso > 0]
    sigma = 0.001 * z * z
    assert np.all(np.abs(valid - z) <= 5 * sigma + 0.0005)
    assert abs(np.median(valid) - z) < 0.002 and 0.7 * sigma < valid.std() < 1.3 * sigma
    dropout = 1.0 - valid.size / torso.size
    assert 0.003 < dropout < 0.03  # random holes, about 1 %
    # the left occlusion band: fx * 50 mm * (1/3 - 1/8) ~= 6 px of no depth left of the body's edge
    row = frame.depth_mm[int(t.box.cy + 0.3 * t.box.h)].astype(int)
    left = int(np.flatnonzero(np.abs(row - 3000) < 100)[0])
    band = int(round(frame.intrinsics.fx * 0.05 * (1 / z - 1 / 8.0)))
    assert band == 6 and np.all(row[left - band + 1:left - 1] == 0)
    # background: the wall at 8 m (noisy) or a hole
    wall = frame.depth_mm[5:40, 5:100].astype(float) / 1000.0
    assert np.all((wall == 0) | (np.abs(wall - 8.0) < 5 * 0.064))
    assert np.any(wall == 0) and np.mean(wall > 0) > 0.9


def test_nearer_object_occludes_in_colour_and_depth(cam):
    far, near = SceneObject("person", (0.0, 0.0, 5.0)), SceneObject("cat", (0.0, 0.0, 1.5))
    both = cam.render([near, far])  # order in the list must not matter
    alone = cam.render([far])
    t_near, t_far = both.truth
    assert t_far.visible_px < alone.truth[0].visible_px
    cx, cy = int(t_near.box.cx), int(t_near.box.cy)
    patch = both.depth_mm[cy - 5:cy + 5, cx - 5:cx + 5]
    assert np.median(patch[patch > 0]) == pytest.approx(1500, abs=10)


def test_objects_out_of_view_out_of_range_or_behind_the_wall():
    cam = SyntheticCamera(seed=2, wall_depth_m=20.0, max_depth_m=10.0)
    frame = cam.render([SceneObject("person", (0, 0, -2.0)), SceneObject("person", (30.0, 0, 3.0)),
                        SceneObject("person", (0, 0, 12.0))])
    behind, aside, far = frame.truth
    assert behind.box is None and aside.box is None and far.box is not None
    x1, y1, x2, y2 = (int(c) for c in far.box.corners)
    assert np.all(frame.depth_mm[y1:y2, x1:x2] == 0)  # beyond the sensor's range: no depth at all
    hidden = SyntheticCamera(seed=2, wall_depth_m=8.0).render([SceneObject("person", (0, 0, 9.0))])
    assert hidden.truth[0].box is None and hidden.truth[0].visible_px == 0


def test_world_frame_with_a_camera_pose():
    cam = SyntheticCamera(seed=3)
    pose = CameraPose(x=1.0, y=2.0, z=0.5, yaw_rad=math.pi / 2)  # looking along +y (left)
    frame = cam.render([SceneObject("person", (1.5, 6.0, 0.7))], pose=pose)
    [t] = frame.truth
    assert t.position_cam == pytest.approx((0.5, -0.2, 4.0))  # world +x is to the camera's right
    u, v = cam.project(t.position_cam)
    assert abs(t.box.cx - u) <= 1 and abs(t.box.cy - v) <= 1
    pitched = CameraPose(z=1.0, pitch_rad=0.1).to_optical((5.0, 0.0, 1.0))
    # pitched down: a point level with the lens appears above the image centre (optical y < 0)
    assert pitched == pytest.approx((0.0, -5.0 * math.sin(0.1), 5.0 * math.cos(0.1)))


def test_same_seed_same_frames_and_floor_option():
    scene = [SceneObject("person", (0.2, 0.0, 2.5)), SceneObject("cup", (-0.3, 0.2, 1.0))]
    a, b = SyntheticCamera(seed=5), SyntheticCamera(seed=5)
    for _ in range(2):
        fa, fb = a.render(scene), b.render(scene)
        assert np.array_equal(fa.color, fb.color) and np.array_equal(fa.depth_mm, fb.depth_mm)
    assert not np.array_equal(SyntheticCamera(seed=6).render(scene).depth_mm, fa.depth_mm)
    floor = SyntheticCamera(seed=5, camera_height_m=0.5).render([])
    k = floor.intrinsics
    v = 400  # floor distance along the optical axis: h * fy / (v - cy)
    expected_mm = 0.5 * k.fy / (v - k.cy) * 1000
    row = floor.depth_mm[v, 100:540].astype(float)
    assert np.median(row[row > 0]) == pytest.approx(expected_mm, rel=0.01)
    assert floor.color.dtype == np.uint8 and floor.color.shape == (480, 640, 3)


def test_bad_scene_values_are_rejected(cam):
    with pytest.raises(ValueError, match="no sprite"):
        cam.render([SceneObject("unicorn", (0, 0, 2))])
    with pytest.raises(ValueError, match="non-finite"):
        cam.render([SceneObject("person", (0, float("nan"), 2))])
    with pytest.raises(ValueError, match="height_m"):
        cam.render([SceneObject("person", (0, 0, 2), height_m=0.0)])


# --- end to end: rendered person -> real detector -> lexical -> token -------------------------------------
# Below ~2.5 m a 1.7 m person overflows the 42 deg vertical FOV; the token measures the visible part, so
# those positions keep the frame's cut symmetric about the billboard centre (y = 0, body inside in x).
@pytest.mark.model
@pytest.mark.parametrize("pos", [
    (0.0, 0.0, 1.0), (0.15, 0.0, 1.5), (0.3, 0.0, 2.0), (-0.5, 0.0, 2.5), (-0.8, 0.1, 3.5),
    (1.0, -0.1, 4.5), (0.0, 0.0, 6.0), (-1.5, 0.0, 6.0), (2.0, 0.1, 5.5),
])
def test_rendered_person_becomes_a_token_at_its_true_position(detector, pos):
    lexical = pytest.importorskip("perception.lexical")
    cam = SyntheticCamera(seed=int(pos[2] * 10))
    frame = cam.render([SceneObject("person", pos)])
    people = [d for d in detector.detect(frame.color) if d.class_name == "person"]
    assert people, f"the detector found no person at {pos}"
    [token] = lexical.tokens_for_frame([max(people, key=lambda d: d.score)], frame.depth_mm,
                                       frame.intrinsics, frame.stamp_s, colour=frame.color)
    assert token.position_cam is not None
    err = float(np.linalg.norm(np.subtract(token.position_cam, pos)))
    rng = float(np.linalg.norm(pos))
    tolerance = 0.05 if rng <= 2.5 else 0.02 * rng
    assert err <= tolerance, f"token at {token.position_cam}, truth {pos}: error {err:.3f} m > {tolerance:.3f} m"


@pytest.mark.model
@pytest.mark.parametrize("world", [(3.0, 0.4, 0.85), (4.0, -0.8, 0.85), (5.5, 1.2, 0.85)])
def test_person_standing_on_the_floor_seen_from_a_robot_camera(detector, world):
    """World frame: camera 0.5 m above a floor, a 1.7 m person standing on it (centre 0.85 m up)."""
    lexical = pytest.importorskip("perception.lexical")
    cam = SyntheticCamera(seed=4, camera_height_m=0.5)
    frame = cam.render([SceneObject("person", world)], pose=CameraPose(z=0.5))
    truth = frame.truth[0].position_cam
    assert truth == pytest.approx((-world[1], -0.35, world[0]))
    people = [d for d in detector.detect(frame.color) if d.class_name == "person"]
    assert people, f"the detector found no person at {world}"
    [token] = lexical.tokens_for_frame([max(people, key=lambda d: d.score)], frame.depth_mm,
                                       frame.intrinsics, frame.stamp_s)
    err = float(np.linalg.norm(np.subtract(token.position_cam, truth)))
    assert err <= 0.02 * float(np.linalg.norm(truth)), f"token at {token.position_cam}, truth {truth}"

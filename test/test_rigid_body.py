"""One rigid skeleton per user (fusion_poser_ros.runtime.rigid_body and the estimator's
``skeleton`` settings): analytical truths of the fit, and on a real take through the
shipped model, every published form is FK of the orientations through the user's bones."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_body_model import Urdf, random_offsets, random_quats

from fusion_poser_ros import body_model as bm
from fusion_poser_ros import rotations as rot
from fusion_poser_ros import skeleton
from fusion_poser_ros.config import ConfigError
from fusion_poser_ros.mocap import sources
from fusion_poser_ros.runtime import rigid_body as rb
from fusion_poser_ros.runtime import samples
from fusion_poser_ros.runtime.estimator import Estimator
from fusion_poser_ros.runtime.settings import load_estimator_settings
from fusion_poser_ros.synth import noise
from fusion_poser_ros.synth.sensors import synthesize
from fusion_poser_ros.synth.settings import load_settings

J = skeleton.NUM_JOINTS


def bone_vectors(orientations, positions):
    """Each joint in its parent's frame, as the pose has it."""
    par = skeleton.PARENTS[1:]
    return rot.rotate(rot.conjugate(orientations[..., par, :]),
                      positions[..., 1:, :] - positions[..., par, :])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_of_a_rigid_pose_is_that_pose(seed):
    rng = np.random.default_rng(seed)
    bones = random_offsets(rng)
    q = random_quats(rng, (J,))
    p = rb.fk_positions(q, bones, rng.normal(size=3))
    np.testing.assert_allclose(p, skeleton.positions_from_global(q, bones, p[0]), atol=1e-12)
    for every in (False, True):
        for own in (False, True):       # fit, directions
            q2, p2 = rb.fit_to_positions(q, p, bones, every_bone=every, p1_directions=own)
            np.testing.assert_allclose(p2, p, atol=1e-12)
            assert rot.angle_between(q2, q).max() < 1e-7


@pytest.mark.parametrize("mode", ["fk", "fit", "directions"])
def test_every_mode_gives_the_users_bones_exactly(mode):
    """Any P1/P2 pair (here unrelated random ones, batched) comes out as one skeleton."""
    rng = np.random.default_rng(4)
    bones = random_offsets(rng)
    q = random_quats(rng, (6, J))
    p1 = rng.normal(scale=0.5, size=(6, J, 3))
    q_out, p_out = rb.rigid_pose(mode, q, p1, bones)
    want = np.broadcast_to(bones[1:], (6, J - 1, 3))
    np.testing.assert_allclose(bone_vectors(q_out, p_out), want, atol=1e-12)
    np.testing.assert_allclose(p_out[:, 0], p1[:, 0])           # hips where P1 puts them
    one = rb.rigid_pose(mode, q[3], p1[3], bones)
    np.testing.assert_allclose(one[1], p_out[3], atol=1e-12)


@pytest.mark.parametrize("every", [False, True])
def test_fit_points_limb_bones_at_p1_and_keeps_p2s_twist_and_the_rest(every):
    rng = np.random.default_rng(5)
    bones = bm.DEFAULT_BONE_OFFSETS
    truth = random_quats(rng, (J,))
    p1 = rb.fk_positions(truth, bones * 1.1, np.zeros(3))   # P1 of a 10 % larger body
    q2 = rot.normalize(truth + rng.normal(scale=0.05, size=truth.shape))
    q, p = rb.fit_to_positions(q2, p1, bones, every_bone=every)
    for j, name in enumerate(skeleton.JOINTS):
        child = skeleton.MAIN_CHILD.get(name)
        if child is None or not (every or j in rb.FIT_JOINTS):   # P2's orientation
            assert rot.angle_between(q[j], q2[j]) < 1e-9, name
            continue
        c = skeleton.JOINT_INDEX[child]
        want = p1[c] - p[j]
        got = p[c] - p[j]
        cos = want @ got / np.linalg.norm(want) / np.linalg.norm(got)
        assert cos > 1 - 1e-12, name
        # the turn is the smallest one: the twist about the bone is P2's
        axis = got / np.linalg.norm(got)
        before = rot.rotate(q2[j], bones[c]) / np.linalg.norm(bones[c])
        turn = rot.multiply(q[j], rot.conjugate(q2[j]))
        turn_axis = turn[1:] / max(np.linalg.norm(turn[1:]), 1e-15)
        assert abs(turn_axis @ axis) < 1e-6 and abs(turn_axis @ before) < 1e-6, name


def test_directions_recover_the_pose_of_a_body_with_other_proportions():
    """P1 of a body with longer arms and legs than the user's bones (the network's average
    body against a bone file), P2 exact: ``directions`` gives the true orientations, so
    the positions are the true pose through the user's bones; ``fit`` aims each forearm
    and shank from a start joint that the first bone's length has moved, and misses."""
    rng = np.random.default_rng(9)
    bones = bm.DEFAULT_BONE_OFFSETS
    other = bones.copy()
    for name in ("LeftForeArm", "RightForeArm", "LeftHand", "RightHand"):
        other[skeleton.JOINT_INDEX[name]] *= 1.15        # upper arm and forearm
    for name in ("LeftLeg", "RightLeg", "LeftFoot", "RightFoot"):
        other[skeleton.JOINT_INDEX[name]] *= 1.12        # thigh and shank
    truth = random_quats(rng, (4, J))
    p1 = rb.fk_positions(truth, other, rng.normal(size=(4, 3)))
    q, p = rb.rigid_pose("directions", truth, p1, bones)
    np.testing.assert_allclose(p, rb.fk_positions(truth, bones, p1[:, 0]), atol=1e-9)
    assert rot.angle_between(q, truth).max() < 1e-6
    q_fit, _ = rb.rigid_pose("fit", truth, p1, bones)
    assert rot.angle_between(q_fit, truth).max() > 1e-3


def test_degenerate_targets_keep_p2():
    """An elbow predicted on the shoulder gives no direction: the upper arm keeps P2's."""
    rng = np.random.default_rng(6)
    bones = bm.DEFAULT_BONE_OFFSETS
    q = random_quats(rng, (J,))
    p1 = rb.fk_positions(q, bones, np.zeros(3))
    arm, elbow = skeleton.JOINT_INDEX["LeftArm"], skeleton.JOINT_INDEX["LeftForeArm"]
    p1[elbow] = p1[arm]
    q_out, p_out = rb.fit_to_positions(q, p1, bones, every_bone=True)
    assert rot.angle_between(q_out, q).max() < 1e-7
    np.testing.assert_allclose(p_out, rb.fk_positions(q, bones, np.zeros(3)), atol=1e-12)


def _reference_fit(q, p1, bones, joints):
    """The fit's definition joint by joint, parents first (index order), FK each time."""
    q = q.copy()
    for j, name in enumerate(skeleton.JOINTS):
        child = skeleton.MAIN_CHILD.get(name)
        if child is None or j not in joints:
            continue
        c = skeleton.JOINT_INDEX[child]
        pos = skeleton.positions_from_global(q, bones, p1[0])
        q[j] = rot.multiply(rb._turn_between(pos[c] - pos[j], p1[c] - pos[j]), q[j])
    return rot.canonical(q), skeleton.positions_from_global(q, bones, p1[0])


@pytest.mark.parametrize("groups", [None, ("arms", "legs"), ("arms", "legs", "spine"),
                                    ("spine", "legs")])
def test_fit_in_stages_is_the_joint_by_joint_fit_and_fk_of_its_orientations(groups):
    """The batched stages give what turning one joint at a time does; the positions are FK
    of the returned orientations; a batch is its frames one by one. None: every bone."""
    rng = np.random.default_rng(8)
    bones = random_offsets(rng)
    q = random_quats(rng, (5, J))
    p1 = rb.fk_positions(random_quats(rng, (5, J)), bones * 1.2, rng.normal(size=(5, 3)))
    p1[1] += rng.normal(scale=0.2, size=(J, 3))
    p1[2, skeleton.JOINT_INDEX["LeftLeg"]] = p1[2, skeleton.JOINT_INDEX["LeftUpLeg"]]
    every = groups is None
    joints = range(J) if every else rb.fit_joints(groups)
    kw = {} if every else {"joints": joints}
    q_out, p_out = rb.fit_to_positions(q, p1, bones, every_bone=every, **kw)
    assert q_out.shape == q.shape and p_out.shape == p1.shape
    np.testing.assert_allclose(p_out, rb.fk_positions(q_out, bones, p1[:, 0]), atol=1e-12)
    for f in range(5):
        want_q, want_p = _reference_fit(q[f], p1[f], bones, joints)
        np.testing.assert_allclose(q_out[f], want_q, atol=1e-12)
        np.testing.assert_allclose(p_out[f], want_p, atol=1e-12)
        one_q, one_p = rb.fit_to_positions(q[f], p1[f], bones, every_bone=every, **kw)
        np.testing.assert_allclose(one_q, q_out[f], atol=1e-12)
        np.testing.assert_allclose(one_p, p_out[f], atol=1e-12)


def test_fit_groups():
    assert rb.fit_joints(["arms", "legs"]) == tuple(sorted(rb.FIT_JOINTS))
    every = rb.fit_joints(list(rb.FIT_GROUPS))
    assert {skeleton.JOINTS[j] for j in every} == {"Hips", "Spine", "Spine1", "Neck"} | {
        skeleton.JOINTS[j] for j in rb.FIT_JOINTS}
    with pytest.raises(ValueError, match="torso"):
        rb.fit_joints(["arms", "torso"])


def test_spine_fit_holds_a_many_segment_spine(data):
    """A real HDM05 take (its spine has two segments where ours has one joint): the truth's
    own rotations through fixed bones (its median bone vectors) miss its upper body, as
    P2 through the user's bones would; turning the spine towards the true joints brings
    every upper-body joint nearer. The truth stands in for a perfect P1 and P2."""
    take = sources.load_take(next(r for r in sources.discover(data / "hdm05.zip")
                                  if r.take_id == "hdm05/HDM_dg_squat1Reps_027_120"))
    p, q = take.positions[::10], take.rotations[::10]
    bones = np.vstack([take.offsets[:1], np.median(bone_vectors(q, p), axis=0)])
    limbs = np.linalg.norm(rb.fit_to_positions(q, p, bones)[1] - p, axis=-1)
    spine = np.linalg.norm(rb.fit_to_positions(
        q, p, bones, joints=rb.fit_joints(["arms", "legs", "spine"]))[1] - p, axis=-1)
    upper = [skeleton.JOINT_INDEX[j] for j in ("Neck", "Head", "LeftArm", "RightHand")]
    assert limbs[:, upper].mean() > 0.01                  # metres: the rigid body misses
    assert spine[:, upper].mean() < 0.5 * limbs[:, upper].mean()
    legs = [skeleton.JOINT_INDEX[j] for j in ("LeftFoot", "RightFoot")]
    np.testing.assert_allclose(spine[:, legs], limbs[:, legs], atol=1e-12)


def test_unknown_mode_is_refused_naming_the_key(tmp_path):
    text = (load_estimator_settings().source and
            open(load_estimator_settings().source, encoding="utf-8").read())
    bad = tmp_path / "estimator.yaml"
    bad.write_text(text.replace("  positions: fit", "  positions: ik"), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"skeleton\.positions.*'ik'"):
        load_estimator_settings(bad)


# --------------------------------------------------------------------------- live estimator


@pytest.fixture(scope="module")
def outputs(data):
    """Poses of a real CMU take through the shipped model, default settings (fit)."""
    ref = sources.classify(str(data / "cmu.tar.xz"), "cmu/bvh_mb2/02/02_01.bvh")
    take = sources.load_take(ref)
    synth = load_settings()
    streams = synthesize(take, synth, "realistic", noise.rng_for(0, take.take_id))
    est = Estimator(load_estimator_settings())
    table = samples.from_streams(streams)
    out = [o for o in samples.run(est, table, "first", "") if o.has_pose]
    assert len(out) > 50
    return est, out[::3]


def test_published_pose_is_fk_of_its_orientations_through_the_users_bones(outputs):
    """Bones measured at calibration (the network's reading of this body), kept with the
    saved calibration, and every pose is exactly FK through them."""
    est, out = outputs
    bones = est.bones
    state = est.calibration_state()
    assert not np.allclose(bones, bm.scaled_offsets(state["standing_height_m"]), atol=0.005)
    lengths = np.linalg.norm(bones[1:], axis=-1)
    assert 0.3 < np.linalg.norm(bones[skeleton.JOINT_INDEX["LeftLeg"]]) < 0.55   # thigh
    assert np.all((lengths > 0.03) & (lengths < 0.6))         # a person's bones, metres
    again = Estimator(load_estimator_settings())
    again.load_calibration_state(state)
    np.testing.assert_allclose(again.bones, bones)
    for o in out:
        for p, q in ((o.body_positions, o.body_orientations), (o.positions, o.orientations)):
            np.testing.assert_allclose(bone_vectors(q, p), bones[1:], atol=1e-9)


def test_joint_state_through_robot_description_draws_the_body_pose(outputs):
    """What robot_state_publisher and RViz draw (FK of JointState through the URDF of the
    estimator's bones, the TF root at the Hips) is the BodyPose to < 1 mm."""
    est, out = outputs
    urdf = Urdf(bm.urdf_xml(est.bones))
    worst = 0.0
    for o in out:
        names, angles = bm.joint_state(o.orientations)
        poses = urdf.fk(dict(zip(names, angles, strict=True)), o.positions[0],
                        rot.to_matrix(o.orientations[0]))
        drawn = np.stack([poses[j][1] for j in skeleton.JOINTS])
        worst = max(worst, float(np.abs(drawn - o.positions).max()))
    assert worst < 1e-6


def test_network_mode_is_the_raw_prediction(outputs, data):
    """``network`` publishes P1 as predicted: bone lengths are not fixed (why fit exists)."""
    est, out = outputs
    s = load_estimator_settings()
    raw = Estimator(s.replaced(skeleton=dataclasses.replace(s.skeleton, positions="network")))
    ref = sources.classify(str(data / "cmu.tar.xz"), "cmu/bvh_mb2/02/02_01.bvh")
    take = sources.load_take(ref)
    streams = synthesize(take, load_settings(), "realistic", noise.rng_for(0, take.take_id))
    got = [o for o in samples.run(raw, samples.from_streams(streams), "first", "")
           if o.has_pose][::3]
    lengths = np.stack([np.linalg.norm(bone_vectors(o.body_orientations, o.body_positions),
                                       axis=-1) for o in got])
    assert lengths.std(axis=0).max() > 0.005         # metres, frame to frame
    fit_lengths = np.stack([np.linalg.norm(bone_vectors(o.body_orientations, o.body_positions),
                                           axis=-1) for o in out])
    assert fit_lengths.std(axis=0).max() < 1e-9


def test_measured_bones_take_their_imus_orientation_and_stay_rigid(data):
    """``skeleton.measured``: those bones are the IMU's calibrated orientation of the pose's
    own frame (the model's input at offset 0), the rest as fitted, and the pose is still
    FK through the user's bones."""
    s = load_estimator_settings()
    sites = ["left_wrist", "left_leg", "right_leg"]
    est = Estimator(s.replaced(skeleton=dataclasses.replace(s.skeleton, measured=sites)))
    est.keep_inputs = True
    ref = sources.classify(str(data / "cmu.tar.xz"), "cmu/bvh_mb2/02/02_01.bvh")
    take = sources.load_take(ref)
    streams = synthesize(take, load_settings(), "realistic", noise.rng_for(0, take.take_id))
    out = [o for o in samples.run(est, samples.from_streams(streams), "first", "")
           if o.has_pose][::5]
    assert len(out) > 10
    now = list(s.window_offsets).index(0)
    for o in out:
        for site in sites:
            k = skeleton.SENSOR_SITES.index(site)
            q_in = rot.canonical(o.window[now, 1 + 7 * k:5 + 7 * k])
            bone = skeleton.JOINT_INDEX[skeleton.SITE_BONES[site]]
            np.testing.assert_allclose(o.body_orientations[bone], q_in, atol=1e-12)
        np.testing.assert_allclose(bone_vectors(o.body_orientations, o.body_positions),
                                   est.bones[1:], atol=1e-9)


@pytest.mark.parametrize(("key", "value", "named"), [
    ("measured", "[left_leg, left_knee]", "left_knee"),   # not a sensor site
    ("fit", "[arms, torso]", "torso"),                    # not a fit group
    ("fit", "[arms, arms]", "arms"),                      # twice
])
def test_unknown_skeleton_list_entry_is_refused(tmp_path, key, value, named):
    bad = tmp_path / "estimator.yaml"
    bad.write_text(f"extends: {load_estimator_settings().source}\n"
                   f"skeleton: {{{key}: {value}}}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=rf"skeleton\.{key}.*{named}"):
        load_estimator_settings(bad)

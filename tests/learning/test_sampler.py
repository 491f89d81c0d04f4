"""The gat_cvae and pointnet_cvae samplers on tiny models trained on synthetic data."""

import numpy as np
from pathlib import Path

import pytest

from learning_synthetic import GRASP, PULL, FakeSkill, TABLE_Z, make_sample, table_cloud
from rpo_framework.errors import RpoError
from rpo_framework.geometry import make_transform, pose_error, rotation_about, transform_points
from rpo_framework.interfaces import CloudState, SampleContext
from rpo_framework.scene import Surface
from rpo_plugins.samplers import learned
from rpo_plugins.samplers.learned import GATCVAESampler, PointNetCVAESampler

TABLE = Surface(name="table", kind="table")
SHELF = Surface(name="shelf", top=[0.45, 0.3, 0.25], size=[0.3, 0.4, 0.02])


def observed(seed=12345, size=(0.06, 0.08, 0.05)):
    s = make_sample("grasp_reorient", np.asarray(size), 99, seed, table_cloud())
    return s, CloudState(points=s.points, points_ds=s.points_ds, T_from_root=np.eye(4), root_id=1, surface="table")


def context(seed=0, **kw):
    kw.setdefault("surfaces", {"table": TABLE})
    kw.setdefault("surface_points", {"table": table_cloud()})
    return SampleContext(step=0, last=False, rng=np.random.default_rng(seed), **kw)


def check_valid(params, points, arms, max_contact_dist=0.05):
    for p in params:
        R = p.T_o[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert set(p.T_pc) == set(arms)
        for T in p.T_pc.values():
            np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
            assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
            assert np.linalg.norm(points - T[:3, 3], axis=1).min() < max_contact_dist


def test_plugin_registers_both_samplers():
    assert learned.rpo_register_samplers() == [GATCVAESampler, PointNetCVAESampler]
    assert GATCVAESampler.name == "gat_cvae" and PointNetCVAESampler.name == "pointnet_cvae"


def test_pull_proposals_are_planar_with_contacts_on_the_cloud(trained_models):
    s, cloud = observed()
    out = GATCVAESampler(checkpoints=str(trained_models)).sample(cloud, PULL, context(), 15)
    assert len(out) == 15
    check_valid(out, s.points, ["right"])
    for p in out:
        assert p.T_o[2, 3] == pytest.approx(0.0) and p.T_o[2, 2] == pytest.approx(1.0)
        assert transform_points(p.T_o, s.points)[:, 2].min() == pytest.approx(TABLE_Z, abs=1e-6)
        assert p.target_surface == "table" and 0 <= p.info["contact_index"] < 100
        assert p.mask.shape == (100,) and p.mask.dtype == bool
    assert len({round(p.T_pc["right"][0, 3], 6) for p in out}) > 1  # proposals differ


@pytest.mark.parametrize("cls, variant", [(GATCVAESampler, "joint_mask"), (PointNetCVAESampler, "pointnet")])
def test_reorient_subgoal_registers_the_mask_on_the_table(trained_models, cls, variant):
    s, cloud = observed()
    out = cls(checkpoints=trained_models).sample(cloud, GRASP, context(1), 8)
    assert len(out) == 8
    check_valid(out, s.points, ["left", "right"])
    for p in out:
        assert p.info["variant"] == variant and p.info["icp_init"] in ("pitch", "predicted", "mask_normal")
        on_table = transform_points(p.T_o, s.points_ds[p.mask])
        # ICP lays (at least a plane's worth of) the predicted mask onto the table
        assert (np.abs(on_table[:, 2] - TABLE_Z) < 0.004).sum() >= 3


def test_reorient_onto_a_shelf(trained_models):
    s, cloud = observed()
    shelf_pts = table_cloud(center=(0.45, 0.3), half=0.15, z=0.25)
    ctx = context(2, surfaces={"table": TABLE, "shelf": SHELF},
                  surface_points={"table": table_cloud(), "shelf": shelf_pts}, target_surface="shelf")
    out = GATCVAESampler(checkpoints=trained_models).sample(cloud, GRASP, ctx, 4)
    assert all(p.target_surface == "shelf" for p in out)
    for p in out:
        assert (np.abs(transform_points(p.T_o, s.points_ds[p.mask])[:, 2] - 0.25) < 0.004).sum() >= 3


def test_mask_pipeline_recovers_the_true_subgoal_from_the_true_mask():
    sampler = GATCVAESampler(icp_inits=["mask_normal"])
    for seed in range(4):
        s, _ = observed(seed=500 + seed)
        pts = s.points_ds
        wrong_rotation = s.T_o.copy()
        wrong_rotation[:3, :3] = np.eye(3)  # only the predicted planar position is used
        c = pts.mean(0)
        wrong_rotation[:3, 3] = s.T_o[:3, :3] @ c + s.T_o[:3, 3] - c
        T, mask, info = sampler._register_mask(pts, c, wrong_rotation, s.mask.astype(float), context(), "table")
        _, deg = pose_error(T, s.T_o)
        offset = np.linalg.norm(transform_points(T, s.points) - transform_points(s.T_o, s.points), axis=1).mean()
        assert offset < 0.005 and deg < 4.0, (seed, offset, deg)
        assert info["penetration"] == 0.0


def test_final_step_uses_only_contacts(trained_models):
    s, cloud = observed()
    fixed = make_transform(rotation_about([0, 1, 0], np.pi / 2)) @ make_transform(p=[0.0, 0.0, 0.01])
    out = GATCVAESampler(checkpoints=trained_models).sample(cloud, GRASP, context(3, fixed_subgoal=fixed), 5)
    for p in out:
        np.testing.assert_array_equal(p.T_o, fixed)
        assert p.mask is not None and "icp_init" not in p.info
    check_valid(out, s.points, ["left", "right"])


def test_joint_trans_uses_the_predicted_transform(trained_models):
    s, cloud = observed()
    out = GATCVAESampler(variant="joint_trans", checkpoints=trained_models).sample(cloud, GRASP, context(4), 4)
    check_valid(out, s.points, ["left", "right"])
    assert all(p.mask is None and "icp_init" not in p.info for p in out)


def test_proposals_are_reproducible_from_the_context_rng(trained_models):
    s, cloud = observed()
    sampler = GATCVAESampler(checkpoints=trained_models, contact="mean")
    a = sampler.sample(cloud, GRASP, context(9), 3)
    b = sampler.sample(cloud, GRASP, context(9), 3)
    for p, q in zip(a, b):
        np.testing.assert_array_equal(p.T_o, q.T_o)
        np.testing.assert_array_equal(p.T_pc["left"], q.T_pc["left"])
    assert a[0].info["contact_index"] == -1


def test_a_cloud_of_another_size_is_resampled(trained_models):
    s, _ = observed()
    cloud = CloudState(points=s.points, points_ds=s.points_ds[:60], T_from_root=np.eye(4), surface="table")
    out = GATCVAESampler(checkpoints=trained_models).sample(cloud, PULL, context(), 2)
    assert out[0].info["mask_points"].shape == (100, 3) and out[0].mask.shape == (100,)


def test_missing_checkpoint_names_the_path_and_the_train_command(tmp_path):
    s, cloud = observed()
    sampler = GATCVAESampler(checkpoints=tmp_path, variant="indep_mask")
    with pytest.raises(RpoError) as err:
        sampler.sample(cloud, PULL, context(), 1)
    msg = str(err.value)
    assert str(tmp_path / "indep_mask" / "pull_right" / "best.json") in msg
    assert "rpo train --skill pull_right --model indep_mask" in msg
    per_skill = GATCVAESampler(checkpoints={"pull_right": str(tmp_path / "mine")})
    assert per_skill.run_dir("pull_right") == tmp_path / "mine"


def test_relative_checkpoints_fall_back_to_the_models_folder(tmp_path, monkeypatch):
    models = tmp_path / "models"
    (models / "extra" / "pull_right").mkdir(parents=True)
    monkeypatch.setenv("RPO_MODELS_DIR", str(models))
    monkeypatch.chdir(tmp_path)
    sampler = GATCVAESampler(checkpoints={"pull_right": "extra/pull_right", "push_right": "nowhere/push_right"})
    assert sampler.run_dir("pull_right") == models / "extra" / "pull_right"
    assert sampler.run_dir("push_right") == Path("nowhere/push_right")  # missing anywhere: as given


def test_wrong_model_for_the_skill_is_refused(trained_models):
    s, cloud = observed()
    sampler = GATCVAESampler(checkpoints={"pull_left": trained_models / "joint_mask" / "pull_right"})
    with pytest.raises(RpoError, match="pull_right"):
        sampler.sample(cloud, FakeSkill("pull_left", ("left",), "SE2"), context(), 1)


def test_icp_accept_keeps_the_first_good_registration(monkeypatch):
    import rpo_plugins.samplers.learned as learned

    calls = []
    real_icp = learned.icp
    monkeypatch.setattr(learned, "icp", lambda *a, **k: calls.append(1) or real_icp(*a, **k))
    s, _ = observed(seed=501)
    pts, c = s.points_ds, s.points_ds.mean(0)
    results = {}
    for accept in (0.0, 0.02, 10.0):
        calls.clear()
        T, _, info = GATCVAESampler(icp_accept=accept)._register_mask(pts, c, s.T_o, s.mask.astype(float),
                                                                      context(), "table")
        results[accept] = (len(calls), info["icp_init"], pose_error(T, s.T_o))
    assert results[0.0][0] == 3  # every start registered, the best kept
    assert results[10.0][0] == 1  # anything is good enough: only the most promising start
    assert 1 <= results[0.02][0] <= 3
    for n, init, (cm, deg) in results.values():  # the true mask lands the object where it was sent
        assert cm < 0.5 and deg < 4.0, (n, init, cm, deg)
    with pytest.raises(RpoError, match="icp_accept"):
        GATCVAESampler(icp_accept=-1)


def test_settled_subgoals_put_a_face_flat_on_the_surface(trained_models):
    s, cloud = observed()
    # no surface cloud and the predicted rotation as the only start: subgoals a few degrees off flat
    ctx = lambda: context(3, surface_points={})  # noqa: E731 - the same draws for both samplers
    kw = dict(checkpoints=trained_models, icp_inits=["predicted"])
    raw = GATCVAESampler(settle_subgoals=False, **kw).sample(cloud, GRASP, ctx(), 8)
    sampler = GATCVAESampler(settle_subgoals=True, **kw)
    settled = sampler.sample(cloud, GRASP, ctx(), 8)
    surf = sampler._surface(cloud)  # the faces it settled onto (root frame = world frame here)
    faces = surf.planes

    def most_down(T):  # the face turned most nearly down: its angle from straight down, its height
        k = int(np.argmin([(T[:3, :3] @ f.normal)[2] for f in faces]))
        n = T[:3, :3] @ faces[k].normal
        height = transform_points(T, surf.points[faces[k].indices])[:, 2].mean()
        return np.degrees(np.arccos(np.clip(-n[2], -1, 1))), height

    turned = 0
    for a, b in zip(raw, settled):
        deg_raw, _ = most_down(a.T_o)
        deg, height = most_down(b.T_o)
        if deg_raw <= 15.0:  # within settle_max_deg: that face now lies flat on the table
            assert deg < 1e-4 and height == pytest.approx(TABLE_Z, abs=1e-6)
            assert b.info["settled_deg"] == pytest.approx(deg_raw, abs=1e-6)
            # the centroid stays where ICP and the predicted planar translation put it
            c = s.points.mean(0)
            np.testing.assert_allclose((b.T_o[:3, :3] @ c + b.T_o[:3, 3])[:2], (a.T_o[:3, :3] @ c + a.T_o[:3, 3])[:2],
                                       atol=2e-3)
            turned += deg_raw > 0.1
        else:
            np.testing.assert_allclose(b.T_o, a.T_o)
    assert turned > 0  # some registrations were off flat and got turned
    check_valid(settled, s.points, ["left", "right"])
    with pytest.raises(RpoError, match="settle_max_deg"):
        GATCVAESampler(settle_max_deg=0)


def test_settings_are_validated():
    with pytest.raises(RpoError, match="variants: unknown setting"):
        GATCVAESampler(variants="joint_mask")
    with pytest.raises(RpoError, match="variant"):
        GATCVAESampler(variant="pointnet")
    with pytest.raises(RpoError, match="variant"):
        PointNetCVAESampler(variant="joint_mask")
    with pytest.raises(RpoError, match="icp_inits"):
        GATCVAESampler(icp_inits=["guess"])
    with pytest.raises(RpoError, match="contact"):
        GATCVAESampler(contact="first")
    with pytest.raises(RpoError, match="latent_scale: must be a number in"):
        GATCVAESampler(latent_scale={"pull_right": 0})
    with pytest.raises(RpoError, match="checkpoints: must be a folder or a mapping"):
        GATCVAESampler(checkpoints=3)
    with pytest.raises(RpoError, match="mask_threshold: Input should be less than 1"):
        GATCVAESampler(mask_threshold=1.5)
    assert PointNetCVAESampler().settings["variant"] == "pointnet"
    assert GATCVAESampler(latent_scale={"pull_right": 3}).latent_scale("pull_right") == 3.0


def test_torch_threads_are_restored(trained_models):
    import torch

    s, cloud = observed()
    before = torch.get_num_threads()
    GATCVAESampler(checkpoints=trained_models, torch_threads=2).sample(cloud, PULL, context(), 2)
    assert torch.get_num_threads() == before
    with pytest.raises(RpoError, match="torch_threads"):
        GATCVAESampler(torch_threads=0)


def test_latent_scale_and_fixed_subgoal_oversampling(trained_models):
    from rpo_plugins.samplers.learned import _nearest_subgoals

    from rpo_framework.geometry import make_transform, rotation_about

    # the nearest transforms: rotation angle plus centroid distance per 5 cm
    c = np.array([0.4, 0.0, 0.05])
    fixed = make_transform(rotation_about([0, 1, 0], np.pi / 2), [0.0, 0.0, 0.0])
    T = np.stack([make_transform(rotation_about([0, 1, 0], a), [dx, 0, 0])
                  for a, dx in [(0.0, 0.0), (np.pi / 2, 0.2), (np.pi / 2, 0.0), (1.4, 0.0)]])
    assert list(_nearest_subgoals(T, fixed, c, 2)) == [2, 3]
    # a wider prior spreads the proposals; the sampler draws z ~ N(0, s^2 I)
    s, cloud = observed()
    spread = {}
    for scale in (1.0, 4.0):
        props = GATCVAESampler(checkpoints=trained_models, latent_scale=scale).sample(cloud, PULL, context(), 40)
        spread[scale] = np.std([p.T_o[:2, 3] for p in props], axis=0).sum()
    assert spread[4.0] > spread[1.0]
    # per skill: a mapping names the skills it widens, the others keep the paper's prior
    per_skill = GATCVAESampler(checkpoints=trained_models, latent_scale={PULL.name: 4.0})
    assert per_skill.latent_scale(PULL.name) == 4.0 and per_skill.latent_scale("grasp_reorient") == 1.0
    props = per_skill.sample(cloud, PULL, context(), 40)
    assert np.std([p.T_o[:2, 3] for p in props], axis=0).sum() == pytest.approx(spread[4.0])
    with pytest.raises(RpoError, match="latent_scale"):
        GATCVAESampler(latent_scale=0)
    with pytest.raises(RpoError, match="latent_scale"):
        GATCVAESampler(latent_scale={"pull_right": "wide"})
    with pytest.raises(RpoError, match="fixed_subgoal_oversample"):
        GATCVAESampler(fixed_subgoal_oversample=0)


def test_contacts_are_turned_flat_onto_the_nearest_face(trained_models):
    from rpo_framework.geometry import object_surface, with_support_face

    s, cloud = observed()
    faces = np.array([pl.normal for pl in with_support_face(object_surface(cloud.points)).planes])
    kw = dict(checkpoints=trained_models, antipodal_normal_deg=180, antipodal_line_deg=180)  # the same draws
    as_is = GATCVAESampler(align_contacts=False, **kw).sample(cloud, GRASP, context(3), 20)
    flat = GATCVAESampler(**kw).sample(cloud, GRASP, context(3), 20)
    turned = 0
    for a, b in zip(as_is, flat):
        for arm in GRASP.arms:
            Ta, Tb = a.T_pc[arm], b.T_pc[arm]
            np.testing.assert_allclose(Ta[:3, 3], Tb[:3, 3])  # the position is the network's
            np.testing.assert_allclose(Tb[:3, :3] @ Tb[:3, :3].T, np.eye(3), atol=1e-9)
            if not np.allclose(Ta[:3, :3], Tb[:3, :3]):
                turned += 1
                assert np.max(faces @ Tb[:3, 1]) > np.cos(np.radians(1.0))  # now on a face normal
                # the smallest turn: the palm's front moves no more than its normal does
                turn = np.degrees(np.arccos(np.clip(Ta[:3, 1] @ Tb[:3, 1], -1, 1)))
                front = np.degrees(np.arccos(np.clip(Ta[:3, 2] @ Tb[:3, 2], -1, 1)))
                assert 0 < turn <= 45.0 and front <= turn + 1e-6
    assert turned > 0
    with pytest.raises(RpoError, match="align_contacts"):
        GATCVAESampler(align_contacts="yes")
    with pytest.raises(RpoError, match="align_max_deg"):
        GATCVAESampler(align_max_deg=0)


def test_fixed_subgoal_palms_are_turned_to_clear_the_surface():
    from rpo_framework.robot import palm_frame, palms_clear

    def clears(T, T_o, gap=0.005):
        return bool(palms_clear(T[:3, 3], T[:3, 1], T[:3, 2][None], T_o, TABLE.top_z + gap, TABLE.top_z + gap)[0])

    # a palm on the +y face of a tall box, 6 cm up, its front pointing up: the wrist hangs below the table
    high = make_transform(palm_frame(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])), [0.4, 0.03, TABLE.top_z + 0.06])
    low = high.copy()  # 1 cm up: no in-plane angle keeps a 6.6 cm wide palm above the table
    low[2, 3] = TABLE.top_z + 0.01
    T_pc = np.stack([np.stack([high, high]), np.stack([high, low])])
    stay = np.eye(4)
    assert not clears(high, stay)
    sampler = GATCVAESampler()
    ok = sampler._clear_palms(T_pc, stay, TABLE.top_z, TABLE.top_z)
    assert list(ok) == [True, False]
    for T in (T_pc[0, 0], T_pc[0, 1], T_pc[1, 0]):
        assert clears(T, stay)
        np.testing.assert_allclose(T[:3, 1], high[:3, 1], atol=1e-12)  # the normal and the position are kept
        np.testing.assert_allclose(T[:3, 3], high[:3, 3])
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-9)
        assert abs(T[:3, 2] @ high[:3, 2]) < 1e-6  # the smallest turn that clears: a quarter, front level
    np.testing.assert_allclose(T_pc[1, 1], low)  # one that cannot clear is left as it was
    # the fixed subgoal counts: a pitch that lays the palm's face down cannot be cleared by turning in-plane
    lay = make_transform(rotation_about([1, 0, 0], np.pi / 2), [0.0, 0.0, 0.0])
    T_pc = np.stack([np.stack([high, high])])
    assert list(sampler._clear_palms(T_pc, lay, TABLE.top_z, TABLE.top_z)) == [False]
    with pytest.raises(RpoError, match="palm_angles"):
        GATCVAESampler(palm_angles=0)


def test_fixed_subgoal_proposals_that_clear_come_first(trained_models):
    s, cloud = observed(size=(0.06, 0.08, 0.12))
    fixed = make_transform(rotation_about([0, 0, 1], np.pi / 2))
    ctx = context(3, fixed_subgoal=fixed)
    props = GATCVAESampler(checkpoints=trained_models).sample(cloud, GRASP, ctx, 8)
    sampler = GATCVAESampler(checkpoints=trained_models)
    flags = [bool(sampler._clear_palms(np.stack([[p.T_pc[a] for a in GRASP.arms]]), fixed, TABLE.top_z,
                                       TABLE.top_z)[0]) for p in props]
    assert flags == sorted(flags, reverse=True) and any(flags)
    check_valid(props, s.points, ["left", "right"])


def test_clear_palms_turns_each_palm_clear_of_the_surface_after_its_own_subgoal(trained_models):
    from rpo_framework.robot import palms_clear

    s, cloud = observed(size=(0.06, 0.08, 0.12))

    def clear_share(props):
        ok = [bool(palms_clear(T[:3, 3], T[:3, 1], T[:3, 2][None], p.T_o, TABLE.top_z + 0.005,
                               TABLE.top_z + 0.005)[0]) for p in props for T in p.T_pc.values()]
        return np.mean(ok)

    plain = GATCVAESampler(checkpoints=trained_models).sample(cloud, GRASP, context(3), 12)
    turned = GATCVAESampler(checkpoints=trained_models, clear_palms=True).sample(cloud, GRASP, context(3), 12)
    assert len(turned) == len(plain) == 12
    assert clear_share(turned) > clear_share(plain)
    for a, b in zip(plain, turned):  # the same draws: only the palms turned about their normals
        np.testing.assert_allclose(a.T_o, b.T_o, atol=1e-9)
        for arm in GRASP.arms:
            np.testing.assert_allclose(a.T_pc[arm][:3, 3], b.T_pc[arm][:3, 3], atol=1e-12)
            np.testing.assert_allclose(a.T_pc[arm][:3, 1], b.T_pc[arm][:3, 1], atol=1e-9)
    check_valid(turned, s.points, ["left", "right"])


def test_contacts_align_only_to_faces_within_the_limit(trained_models):
    """A palm turns onto a face within align_max_deg of its normal, not onto one further
    off, and not onto edge points (their normals are no face's)."""
    from rpo_framework.geometry import object_surface, with_support_face
    from rpo_framework.robot import palm_frame

    _, cloud = observed()
    sampler = GATCVAESampler(checkpoints=trained_models)
    top = next(pl for pl in sampler._surface(cloud).planes if pl.normal[2] > 0.99)
    p = sampler._surface(cloud).points[top.indices].mean(axis=0)

    def palm(deg):  # on the top face's centre, its normal tilted deg from +z
        a = np.radians(deg)
        return make_transform(palm_frame(np.array([0.0, np.sin(a), np.cos(a)]), np.array([1.0, 0.0, 0.0])), p)

    np.testing.assert_allclose(sampler._align_contacts(palm(30)[None, None], cloud)[0, 0][:3, 1], top.normal,
                               atol=1e-9)
    np.testing.assert_allclose(sampler._align_contacts(palm(60)[None, None], cloud)[0, 0], palm(60))
    bare = with_support_face(object_surface(cloud.points))
    bare.on_face[:] = False  # every point off the faces: nothing to turn onto
    sampler._surfaces._values[cloud.root_key()] = bare
    np.testing.assert_allclose(sampler._align_contacts(palm(30)[None, None], cloud)[0, 0], palm(30))


def test_level_palms_are_turned_exactly_level(trained_models):
    """With ``level_deg``, a palm within that of vertical (aligned onto a top face the noise
    tilted) is turned to face exactly down about its contact; one further off is left."""
    from rpo_framework.robot import palm_frame

    _, cloud = observed()
    sampler = GATCVAESampler(checkpoints=trained_models, level_deg=3.0)
    p = cloud.points.mean(axis=0)

    def palm(deg):
        a = np.radians(deg)
        return make_transform(palm_frame(np.array([0.0, np.sin(a), np.cos(a)]), np.array([1.0, 0.0, 0.0])), p)

    level = sampler._level_contacts(palm(2.0)[None, None])[0, 0]
    np.testing.assert_allclose(level[:3, 1], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(level[:3, 3], p)
    np.testing.assert_allclose(level[:3, :3] @ level[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(sampler._level_contacts(palm(5.0)[None, None])[0, 0], palm(5.0))


def test_two_palm_proposals_squeeze_antipodally(trained_models):
    from rpo_framework.skills_base import antipodal_angles

    _, cloud = observed()
    free = GATCVAESampler(checkpoints=trained_models, antipodal_normal_deg=180, antipodal_line_deg=180)
    raw = free.sample(cloud, GRASP, context(5), 60)
    off = np.array([antipodal_angles(p.T_pc["left"], p.T_pc["right"]) for p in raw])
    assert np.any((off[:, 0] > 15) | (off[:, 1] > 30))  # the network alone proposes some that do not
    kept = GATCVAESampler(checkpoints=trained_models).sample(cloud, GRASP, context(5), 20)
    assert 0 < len(kept) <= 20
    for p in kept:
        normal, line = antipodal_angles(p.T_pc["left"], p.T_pc["right"])
        assert normal <= 15 + 1e-6 and line <= 30 + 1e-6
    # one palm: no filter, n proposals
    assert len(GATCVAESampler(checkpoints=trained_models).sample(cloud, PULL, context(5), 20)) == 20
    with pytest.raises(RpoError, match="antipodal_oversample"):
        GATCVAESampler(antipodal_oversample=0)

"""The car's MJCF and its VehicleParams: Menagerie-style checks, mass properties, Ackermann geometry."""

import mujoco
import numpy as np
import pytest

from f1tenth_mj.sim import car_model
from f1tenth_mj.vehicle import VehicleParams

SCENE_XML = car_model.CAR_XML.with_name("scene.xml")


def _yaw_inertia_about_com(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Inertia about the vertical through the whole car's centre of mass, summed over its bodies."""
    com = data.subtree_com[1]
    total = 0.0
    for body in range(1, model.nbody):
        rotation = data.xmat[body].reshape(3, 3) @ np.diag(model.body_inertia[body]) @ data.xmat[body].reshape(3, 3).T
        offset = data.xipos[body, :2] - com[:2]
        total += rotation[2, 2] + model.body_mass[body] * offset @ offset
    return total


def _compiled_car(params):
    model = car_model.car_spec(params).compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.mark.parametrize("params", [
    VehicleParams(),
    VehicleParams(lf=0.2, lr=0.15, mass=5.0, yaw_inertia=0.08, cg_height=0.09, wheel_radius=0.06, length=0.6),
])
def test_mass_properties_follow_params(params):
    model, data = _compiled_car(params)
    assert model.body_subtreemass[1] == pytest.approx(params.mass)
    np.testing.assert_allclose(data.subtree_com[1], [0.0, 0.0, params.cg_height], atol=1e-9)
    assert _yaw_inertia_about_com(model, data) == pytest.approx(params.yaw_inertia, rel=1e-6)
    wheel = {name: data.xpos[model.body(f"{name}_wheel").id] for name in car_model.WHEELS}
    assert wheel["front_left"][0] - wheel["rear_left"][0] == pytest.approx(params.wheelbase)
    assert wheel["front_left"][1] - wheel["front_right"][1] == pytest.approx(params.track_width)
    assert wheel["rear_right"][2] == pytest.approx(params.wheel_radius)
    # The collision box with its margin spans the footprint exactly.
    box = model.geom("chassis_collision")
    np.testing.assert_allclose(box.size[:2] + box.margin, [params.length / 2, params.width / 2])


def test_xml_holds_the_default_params():
    """car.xml standing alone is the default car: car_spec with the defaults changes nothing that matters."""
    raw = mujoco.MjModel.from_xml_path(str(car_model.CAR_XML))
    applied = car_model.car_spec(VehicleParams()).compile()
    for field in ("body_mass", "body_pos", "body_ipos", "body_inertia", "geom_size", "geom_pos", "jnt_range",
                  "actuator_ctrlrange", "actuator_gear", "actuator_forcerange", "key_qpos"):
        np.testing.assert_allclose(getattr(raw, field), getattr(applied, field), atol=2e-6, err_msg=field)


def test_menagerie_conventions():
    model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    for kind, count in (("body", model.nbody), ("joint", model.njnt), ("geom", model.ngeom), ("site", model.nsite),
                        ("actuator", model.nu), ("tendon", model.ntendon), ("camera", model.ncam), ("key", model.nkey)):
        unnamed = [i for i in range(1, count) if not getattr(model, kind)(i).name] if kind == "body" else \
            [i for i in range(count) if not getattr(model, kind)(i).name]
        assert not unnamed, f"unnamed {kind}s {unnamed}"
    assert {model.camera(i).name for i in range(model.ncam)} == {"chase", "top"}
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    car_geoms = model.geom_bodyid > 0
    visual = car_geoms & (model.geom_group == 2)
    collision = car_geoms & (model.geom_group == 3)
    assert visual.any() and collision.any() and not (car_geoms & ~visual & ~collision).any()
    assert not model.geom_contype[visual].any() and not model.geom_conaffinity[visual].any()
    # Tyres touch only the floor (explicit pairs); the chassis never collides with its own wheels.
    tyres = [model.geom(f"{name}_tyre").id for name in car_model.WHEELS]
    assert not model.geom_contype[tyres].any() and not model.geom_conaffinity[tyres].any()
    assert sorted(model.pair_geom2) == sorted(tyres)
    assert model.geom_conaffinity[model.geom("chassis_collision").id] == 0


def test_scene_steps_under_random_controls_without_warnings():
    """Menagerie smoke test: random controls within the control ranges for 2 s, no MuJoCo warning."""
    model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(0)
    low, high = model.actuator_ctrlrange.T
    high = np.where(model.actuator_ctrllimited, high, 5.0)
    low = np.where(model.actuator_ctrllimited, low, -5.0)
    for _ in range(40):
        data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_step(model, data, nstep=25)
    assert not data.warning.number.any()
    assert np.isfinite(data.qpos).all()
    # Still upright, on its wheels.
    assert data.xmat[model.body("chassis").id][8] > 0.95


@pytest.mark.parametrize("steering", [-0.4, -0.1, 0.0, 0.05, 0.3, 0.4])
def test_ackermann_round_trip(steering):
    params = VehicleParams()
    left, right = car_model.ackermann_angles(steering, params)
    assert car_model.bicycle_steering(left, right, params) == pytest.approx(steering, abs=1e-12)
    # The inner wheel turns more; both wheels turn about the same point on the rear axle's line.
    if steering > 0:
        assert left > steering > right > 0
    if steering:
        radius = params.wheelbase / np.tan(steering)
        assert params.wheelbase / np.tan(left) == pytest.approx(radius - params.track_width / 2)
        assert params.wheelbase / np.tan(right) == pytest.approx(radius + params.track_width / 2)


def test_attach_places_car_at_pose_on_a_floor():
    scene = mujoco.MjSpec()
    scene.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1])
    car_model.attach_car(scene, VehicleParams(), pose=(1.0, -2.0, 0.5))
    model = scene.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    chassis = model.body("car/chassis").id
    np.testing.assert_allclose(data.xpos[chassis], [1.0, -2.0, VehicleParams().cg_height])
    assert np.arctan2(data.xmat[chassis][3], data.xmat[chassis][0]) == pytest.approx(0.5)
    assert model.npair == 4 and model.nu == 4


def test_bad_scenes_and_params_raise():
    with pytest.raises(ValueError, match="floor"):
        car_model.attach_car(mujoco.MjSpec())
    with pytest.raises(ValueError, match="yaw_inertia"):
        car_model.car_spec(VehicleParams(yaw_inertia=0.001))
    with pytest.raises(ValueError, match="mass"):
        car_model.car_spec(VehicleParams(mass=0.3))

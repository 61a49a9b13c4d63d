"""Built FMUs: validated, simulated alone, equal to the pure math stepped directly, independent
instances, state save/restore, error reporting, reproducible builds."""

import hashlib
import math

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cosim_core.component import LocalFMU
from cosim_core.errors import ComponentError
from fmus.build import MODELS, build_fmus
from formation_law.attack import Attacker
from formation_law.aux import AuxDetector, aux_residual
from formation_law.cart import cart_step, cart_velocity
from formation_law.control import FOLLOWER, LEADER, ControllerObserver, ControllerParams
from formation_law.params import AttackParams, AuxParams, CartProfile, DetectorParams, FLNNParams, RobotParams
from formation_law.robot import acceleration, plant_step, separation_bearing

H = 0.01
RP = RobotParams()


def fmu(fmu_dir, model, name, inputs, outputs, params=None):
    c = LocalFMU(name, fmu_dir / f"{model}.fmu")
    c.setup(0.0, 10.0, params or {}, inputs, outputs)
    return c


@pytest.mark.parametrize("model", sorted(MODELS))
def test_validates_and_simulates_alone(fmu_dir, model):
    path = str(fmu_dir / f"{model}.fmu")
    assert validate_fmu(path) == []
    md = fmpy.read_model_description(path)
    assert float(md.defaultExperiment.stepSize) == 0.01 and float(md.defaultExperiment.stopTime) == 150.0
    units = {"m", "rad", "m/s", "rad/s", "N", "N.m", "m/s2", "rad/s2", "s"}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.name.startswith(("pose.", "vel.", "acc.", "torque.", "tau_", "sep.")):
            assert v.unit in units, v.name
    res = fmpy.simulate_fmu(path, stop_time=1.0, output_interval=0.01)
    assert len(res) == 101 and np.all(np.isfinite(res["time"]))


def test_plant_equals_pure_math(fmu_dir):
    outs = ["pose.x", "pose.y", "pose.theta", "vel.v", "vel.w", "acc.v_dot", "acc.w_dot", "sep.L", "sep.psi"]
    ins = ["torque.tau_v", "torque.tau_w", "leader_pose.x", "leader_pose.y", "leader_pose.theta"]
    x0 = (0.5, -0.3, 0.2, 0.1, 0.0)
    c = fmu(fmu_dir, "RobotPlant", "plant", ins, outs, dict(zip(("init.x", "init.y", "init.theta", "init.v",
                                                                  "init.w"), x0)))
    x = x0
    for k in range(500):
        t = k * H
        tau = (1.0 + math.sin(t), 0.3 * math.cos(2 * t))
        lp = (3.0 + 0.8 * t, 1.0, 0.1 * t)
        c.set_inputs([*tau, *lp])
        o = c.get_outputs()
        ref = (*x, *acceleration(x[3], x[4], *tau, RP), *separation_bearing(lp, x, RP))
        np.testing.assert_allclose(o, ref, rtol=0, atol=1e-12)
        c.step(t, H)
        x = plant_step(x, tau, H, RP)
    c.terminate()


def test_cart_equals_exact_solution(fmu_dir):
    c = fmu(fmu_dir, "ReferenceCart", "cart", [], ["pose.x", "pose.y", "pose.theta", "vel.v", "vel.w"])
    s, prof = (0.0, 0.0, 0.0), CartProfile()
    for k in range(3000):
        t = k * H
        np.testing.assert_allclose(c.get_outputs(), (*s, *cart_velocity(t, prof)), rtol=0, atol=1e-12)
        c.step(t, H)
        s = cart_step(s, t, H, prof)
    c.terminate()


CTRL_OUT = ["torque.tau_v", "torque.tau_w", *(f"x_hat[{i}]" for i in range(1, 6)), "theta_R_hat",
            "residual.norm", "alarm_time", "nn.w_norm"]


def _ctrl_params(role):
    params = {"detector.threshold": 1e-3, "detector.arm_time": 0.5, "mitigation.enable": True,
              "mitigation.delay": 0.5, "init.x_hat[3]": 0.05, "init.theta_R": 0.05}
    if role == FOLLOWER:
        params.update({"init.x_hat[1]": 2.05, "init.x_hat[2]": math.radians(-118)})
    return params


def _pure_ctrl(role, params):
    cp = ControllerParams(detector=DetectorParams(threshold=1e-3, arm_time=0.5),
                          flnn=FLNNParams(enable=True, delay=0.5))
    z0 = [0.0] * 5 + [0.05]
    z0[2] = 0.05
    if role == FOLLOWER:
        z0[0], z0[1] = 2.05, math.radians(-118)
    return ControllerObserver(role, cp, z0)


@pytest.mark.parametrize("role", [LEADER, FOLLOWER])
def test_controller_equals_pure_math_in_closed_loop(fmu_dir, role):
    # each controller drives its own copy of a pure plant; an actuator attack from t = 1 s
    # fires the detector and then the FLNN: every output equal to 1e-12
    model = "LeaderController" if role == LEADER else "FollowerController"
    ys = ["y.x", "y.y", "y.theta", "y.v", "y.w"] if role == LEADER else ["y.L", "y.psi", "y.theta", "y.v", "y.w"]
    refs = (["cart.x", "cart.y", "cart.theta", "cart.v", "cart.w", "cart.v_dot", "cart.w_dot"] if role == LEADER
            else ["leader.theta", "leader.v", "leader.w", "leader.v_dot", "leader.w_dot"])
    c = fmu(fmu_dir, model, "ctrl", ys + refs, CTRL_OUT, _ctrl_params(role))
    co = _pure_ctrl(role, None)
    lead = (0.0, 0.0, 0.0, 0.0, 0.0)
    x_f = x_p = (0.0, 0.0, 0.0, 0.0, 0.0) if role == LEADER else None
    if role == FOLLOWER:
        from formation_law.robot import follower_pose_at
        x_f = x_p = (*follower_pose_at(lead, 2.0, math.radians(-120), 0.0, RP), 0.0, 0.0)
    cart = (0.0, 0.0, 0.0)
    prof = CartProfile()
    for k in range(400):
        t = k * H
        w = (2.0, 0.5) if t >= 1.0 else (0.0, 0.0)
        if role == LEADER:
            ref = (*cart, *cart_velocity(t, prof), 0.0, 0.0)
            y_f, y_p = x_f, x_p
        else:
            ref = (lead[2], lead[3], lead[4], 0.1, 0.0)
            y_f = (*separation_bearing(lead, x_f, RP), *x_f[2:])
            y_p = (*separation_bearing(lead, x_p, RP), *x_p[2:])
        c.set_inputs([*y_f, *ref])
        o = c.get_outputs()
        ev = co.evaluate(y_p, ref)
        exp = [*ev["tau_cmd"], *co.z, ev["residual_norm"], co.alarm_time, float(np.linalg.norm(co.W))]
        np.testing.assert_allclose(o, exp, rtol=0, atol=1e-12)
        c.step(t, H)
        co.step(t, H, y_p, ref, ev)
        x_f = plant_step(x_f, (o[0] + w[0], o[1] + w[1]), H, RP)
        x_p = plant_step(x_p, (ev["tau_cmd"][0] + w[0], ev["tau_cmd"][1] + w[1]), H, RP)
        cart = cart_step(cart, t, H, prof)
        lead = plant_step(lead, (1.0, 0.1), H, RP)
    assert co.alarm_time > 0 and co.mitigating and np.linalg.norm(co.W) > 0  # the test exercised it all
    c.terminate()


def test_aux_detector_equals_pure_math(fmu_dir):
    ins = ["acc.v_dot", "acc.w_dot", "tau_hat.v", "tau_hat.w", "vel_hat.v", "vel_hat.w"]
    outs = [f"residual[{i}]" for i in range(1, 5)] + ["alarm_time"]
    c = fmu(fmu_dir, "AuxDetector", "aux", ins, outs)
    det = AuxDetector(AuxParams(), RP)
    for k in range(1500):
        t = k * H
        u = (0.1 * math.sin(t) + (0.1 if 11 < t < 12 else 0.0), 0.05 * math.cos(t), 0.5 * math.sin(t) + 0.3,
             0.15 * math.cos(t), 0.4, 0.1)
        c.set_inputs(list(u))
        np.testing.assert_allclose(c.get_outputs(), [*aux_residual(det.s), det.alarm_time], rtol=0, atol=1e-12)
        c.step(t, H)
        det.step(t, H, u[:2], u[2:4], u[4:])
    assert det.alarm_time > 0
    c.terminate()


SENS = ("x", "y", "theta", "v", "w", "L", "psi")


def test_attacker_covert_equals_pure_math(fmu_dir):
    ins = ["tau_in.tau_v", "tau_in.tau_w", *(f"sensor_in.{s}" for s in SENS), "leader_pose.x", "leader_pose.y",
           "leader_pose.theta"]
    outs = ["tau_out.tau_v", "tau_out.tau_w", *(f"sensor_out.{s}" for s in SENS)]
    params = {"attack.mode": 2, "attack.onset": 1.0, "attack.duration": 2.0, "attack.offset_v": 0.5,
              "attack.offset_w": -0.5, "attack.sensor_onset": 1.0}
    c = fmu(fmu_dir, "Attacker", "att", ins, outs, params)
    att = Attacker(AttackParams(mode=2, onset=1.0, duration=2.0, offset_v=0.5, offset_w=-0.5, sensor_onset=1.0), RP)
    x = (2.0, 1.0, 0.1, 0.5, 0.0)
    for k in range(500):
        t = k * H
        tau = (0.5 + 0.1 * math.sin(t), 0.05)
        lp = (4.0 + 0.5 * t, 2.0, 0.0)
        s = (*x, *separation_bearing(lp, x, RP))
        c.set_inputs([*tau, *s, *lp])
        np.testing.assert_allclose(c.get_outputs(), [*att.torque(t, tau), *att.sensors(t, s, lp)], rtol=0, atol=1e-12)
        c.step(t, H)
        att.step(t, H, tau, s)
        x = plant_step(x, att.torque(t, tau), H, RP)
    c.terminate()


def test_two_instances_are_independent(fmu_dir):
    outs = ["pose.x", "vel.v"]
    a = fmu(fmu_dir, "RobotPlant", "a", ["torque.tau_v"], outs)
    b = fmu(fmu_dir, "RobotPlant", "b", ["torque.tau_v"], outs, {"robot.m": 10.0})
    xa = xb = (0.0,) * 5
    for k in range(200):
        a.set_inputs([1.0])
        b.set_inputs([3.0])
        a.step(k * H, H)
        b.step(k * H, H)
        xa = plant_step(xa, (1.0, 0.0), H, RP)
        xb = plant_step(xb, (3.0, 0.0), H, RobotParams(m=10.0))
    np.testing.assert_allclose(a.get_outputs(), (xa[0], xa[3]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.get_outputs(), (xb[0], xb[3]), rtol=0, atol=1e-12)
    a.terminate()
    b.terminate()


@pytest.mark.parametrize("model", ["LeaderController", "Attacker", "AuxDetector", "RobotPlant"])
def test_state_save_restore_replays_bit_for_bit(fmu_dir, model):
    c = LocalFMU("s", fmu_dir / f"{model}.fmu")
    ins = [n for n, v in c.variables.items() if v.causality == "input" and v.type == "Real"]
    outs = [n for n, v in c.variables.items() if v.causality == "output" and v.type == "Real"]
    params = {"LeaderController": _ctrl_params(LEADER),
              "Attacker": {"attack.mode": 2, "attack.onset": 0.2, "attack.sensor_onset": 0.2, "attack.offset_v": 1.0,
                           "noise.seed": 4, "noise.stream": 2, "noise.x": 0.01, "noise.psi": 0.02, "noise.tau_v": 0.1},
              }.get(model, {})
    c.setup(0.0, 10.0, params, ins, outs)

    def drive(k0, n):
        rows = []
        for k in range(k0, k0 + n):
            t = k * H
            c.set_inputs([0.3 * math.sin(t + i) + 0.5 for i in range(len(ins))])
            rows.append(c.get_outputs())
            c.step(t, H)
        return np.array(rows)

    drive(0, 150)  # past the alarm and mitigation for the controller, the covert onset for the attacker
    state = c.get_state()
    first = drive(150, 160)  # (past a block of the attacker's noise draws: step 256)
    c.set_state(state)
    again = drive(150, 160)
    assert np.array_equal(first, again)
    assert np.ptp(first, axis=0).max() > 0  # the replay is not trivially constant
    c.terminate()


def test_python_error_in_fmu_names_instance_time_and_error(fmu_dir):
    # at initialisation: a follower observer at L = 0 divides by zero in eq. (4)
    bad = LocalFMU("f7.ctrl", fmu_dir / "FollowerController.fmu")
    with pytest.raises(ComponentError) as info:
        bad.setup(0.0, 10.0, {"init.x_hat[1]": 0.0}, ["y.L"], ["torque.tau_v"])
    msg = str(info.value)
    assert "'f7.ctrl'" in msg and "ZeroDivisionError" in msg and "initialisation" in msg and "at t=0" in msg
    # during a step: a non-finite torque reaching the plant
    p = fmu(fmu_dir, "RobotPlant", "leader.plant", ["torque.tau_v"], ["pose.x"])
    for k in range(3):
        p.set_inputs([1.0])
        p.step(k * H, H)
    p.set_inputs([float("nan")])
    with pytest.raises(ComponentError) as info:
        p.step(0.03, H)
    msg = str(info.value)
    assert "'leader.plant'" in msg and "doStep at t=0.03" in msg and "ValueError" in msg and "not finite" in msg
    p.terminate()


def test_build_is_reproducible(tmp_path, fmu_dir):
    again = build_fmus(tmp_path / "again", models=["RobotPlant", "Attacker"])
    for model, path in again.items():
        assert hashlib.sha256(path.read_bytes()).hexdigest() == \
            hashlib.sha256((fmu_dir / f"{model}.fmu").read_bytes()).hexdigest()


def test_pythonfmu_class_lookup_reference_is_compensated_exactly(fmu_dir):
    # pythonfmu's findClass takes one reference of the entry module's dict per fmi2Instantiate;
    # the entry module returns exactly one (fmus/build.py): the count is unchanged by instances
    import sys

    first = LocalFMU("probe0", fmu_dir / "Attacker.fmu")
    first.setup(0.0, 1.0, {}, [], [])
    name = next(n for n in sys.modules if n.startswith("fmu_attacker_"))
    globals_dict = sys.modules[name].__dict__
    before = sys.getrefcount(globals_dict)
    comps = []
    for i in range(5):
        c = LocalFMU(f"probe{i + 1}", fmu_dir / "Attacker.fmu")
        c.setup(0.0, 1.0, {}, [], [])
        comps.append(c)
    assert sys.getrefcount(globals_dict) == before
    for c in [first, *comps]:
        c.terminate()
    assert sys.getrefcount(globals_dict) == before


def test_every_signal_name_is_a_variable_of_the_fmus():
    # fmus/names.py is the one vocabulary: each of its variable names is defined by an FMU table
    from fmus import names

    defined = set()
    for model, module in MODELS.items():
        cls = getattr(__import__(f"fmus.sources.{module}", fromlist=[model]), model)
        defined |= {v.name for v in cls.VARS}
    groups = [v for k, v in vars(names).items() if k.isupper() and isinstance(v, tuple) and k != "ROLES"]
    singles = [v for k, v in vars(names).items() if k.isupper() and isinstance(v, str)
               and k not in ("PLANT", "CTRL", "AUX", "ATTACKER", "CART")]
    used = {n for g in groups for n in g if "." in n} | set(singles)
    assert used and used <= defined, sorted(used - defined)


def test_percent_signs_in_an_fmu_error_reach_the_host_as_text(fmu_dir):
    # the slave's log text is the printf format of fmi2CallbackLogger: a '%' in an error message
    # used to be read as a conversion by the formatting logger (segfault); it arrives literally
    c = LocalFMU("cart", fmu_dir / "ReferenceCart.fmu")
    with pytest.raises(ComponentError) as info:
        c.setup(0.0, 1.0, {"cart.w_profile": "bad %s%s%n%s profile"}, [], ["pose.x"])
    assert "segment 'bad %s%s%n%s profile'" in str(info.value)


def test_each_feedthrough_part_is_computed_once_when_its_inputs_change(fmu_dir):
    """The plant's acceleration waits for the torque, its separation for the leader's pose:
    setting one input group recomputes that part alone, reading again recomputes nothing,
    and the values equal the pure math."""
    import gc

    c = fmu(fmu_dir, "RobotPlant", "parts_plant", ["torque.tau_v", "torque.tau_w", "leader_pose.x", "leader_pose.y",
                                                   "leader_pose.theta"], ["acc.v_dot", "acc.w_dot", "sep.L", "sep.psi"])
    slave = next(o for o in gc.get_objects() if type(o).__name__ == "RobotPlant" and not isinstance(o, type)
                 and getattr(o, "instance_name", None) == "parts_plant")
    calls = {"compute_acc": 0, "compute_sep": 0}
    for name in calls:
        method = getattr(slave, name)

        def counted(t, method=method, name=name):
            calls[name] += 1
            method(t)
        setattr(slave, name, counted)
    c.get_range(0, 4)  # after initialisation: nothing stale
    assert calls == {"compute_acc": 0, "compute_sep": 0}
    c.set_inputs([2.0, -0.5], (0, 1))
    assert c.get_range(0, 2) == list(acceleration(0.0, 0.0, 2.0, -0.5, RP))
    assert calls == {"compute_acc": 1, "compute_sep": 0}
    c.set_inputs([1.0, 0.5, 0.3], (2, 3, 4))
    x0 = (0.0, 0.0, 0.0, 0.0, 0.0)
    assert c.get_range(2, 4) == list(separation_bearing((1.0, 0.5, 0.3), x0, RobotParams(d=0.4)))
    c.get_range(0, 4)
    c.set_inputs([1.0, 0.5, 0.3], (2, 3, 4))  # the same values: nothing changes
    c.get_range(0, 4)
    assert calls == {"compute_acc": 1, "compute_sep": 1}
    c.step(0.0, H)  # the state changed: both parts are stale again, computed once each
    c.get_range(0, 4)
    c.get_range(0, 4)
    assert calls == {"compute_acc": 2, "compute_sep": 2}
    c.terminate()


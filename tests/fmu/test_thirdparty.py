"""The FMUs outside this project's master: fmpy alone, libcosim, an FMU container."""

import fmpy
import numpy as np
import pytest

from cosim_core.component import LocalFMU
from cosim_core.master import Master
from cosim_core.ssp import write_ssp
from formation_law.control import ControllerParams, true_tracking_error
from orchestrator.model.formation import leader_pair_system
from orchestrator.run.thirdparty import build_container, run_libcosim

INIT_PLANT = {"init.x": -0.3, "init.y": 0.2, "init.theta": 0.05}
INIT_CTRL = {"init.x_hat[1]": -0.28, "init.x_hat[2]": 0.18, "init.x_hat[3]": 0.06, "init.theta_R": 0.06}
Y = (("pose.x", "x"), ("pose.y", "y"), ("pose.theta", "theta"), ("vel.v", "v"), ("vel.w", "w"))
CART = (*Y, ("acc.v_dot", "v_dot"), ("acc.w_dot", "w_dot"))
STOP = 30.0


def pair_system(fmu_dir):
    """Leader plant + controller-observer tracking the cart, torque straight to the plant."""
    return leader_pair_system(fmu_dir, INIT_PLANT, INIT_CTRL)


RECORD = [("plant", "pose.x"), ("plant", "pose.y"), ("plant", "pose.theta"), ("plant", "vel.v"), ("plant", "vel.w"),
          ("cart", "pose.x"), ("cart", "pose.y"), ("cart", "pose.theta"), ("ctrl", "theta_R_hat"),
          ("ctrl", "vc.v"), ("ctrl", "vc.w")]


def tracking_norm(data):
    cp = ControllerParams()
    out = []
    for row in data:
        x, ref = tuple(row[0:5]), (*row[5:8], 0.8, 0.0, 0.0, 0.0)
        e = true_tracking_error("leader", x, row[8], (row[9], row[10]), ref, cp)
        out.append(float(np.linalg.norm(e)))
    return np.array(out)


@pytest.fixture(scope="module")
def fmpy_pair(fmu_dir):
    s = pair_system(fmu_dir)
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    m = Master(s, comps, 0.01, 0.0, STOP, record=RECORD)
    m.setup()
    res = m.run()
    m.terminate()
    assert res.error is None
    return res


def test_pair_in_libcosim_tracks_like_fmpy(fmu_dir, tmp_path, fmpy_pair):
    ssp = write_ssp(pair_system(fmu_dir), tmp_path / "pair.ssp", {"stop": STOP, "step": 0.01})
    t, data = run_libcosim(ssp, 0.01, STOP, RECORD)
    ours = fmpy_pair.data[1:, 1:]
    np.testing.assert_allclose(t, fmpy_pair.time[1:], atol=1e-9)
    e_lc, e_ours = tracking_norm(data), tracking_norm(ours)
    # both converge onto the cart from an initial tracking error of about 2
    assert e_ours[0] > 1.9 and e_lc[0] > 1.9
    # our master resolves the controller's direct feedthrough (torque from the current
    # measurement) at each communication point: the error goes to zero. libcosim transfers
    # outputs read after the previous step: a one-step lag in the loop leaves ~0.015.
    late = t >= 10
    assert e_ours[late].max() < 2e-3
    assert e_lc[late].max() < 0.02 and e_lc[late].mean() > 5 * e_ours[late].mean()
    # the trajectories agree within 3 cm during the initial transient (from 2 m off the
    # cart, the one-step lag matters most) and within 2 cm afterwards (the lag is ~1.5 cm)
    np.testing.assert_allclose(data[:, :3], ours[:, :3], atol=0.03)
    np.testing.assert_allclose(data[t >= 10, :3], ours[t >= 10, :3], atol=0.02)


def test_pair_in_fmu_container_runs_in_fmpy(fmu_dir, tmp_path, fmpy_pair):
    fmus = {"cart.fmu": fmu_dir / "ReferenceCart.fmu", "plant.fmu": fmu_dir / "RobotPlant.fmu",
            "ctrl.fmu": fmu_dir / "LeaderController.fmu"}
    links = [(("plant.fmu", a), ("ctrl.fmu", f"y.{b}")) for a, b in Y]
    links += [(("cart.fmu", a), ("ctrl.fmu", f"cart.{b}")) for a, b in CART]
    links += [(("ctrl.fmu", f"torque.{c}"), ("plant.fmu", f"torque.{c}")) for c in ("tau_v", "tau_w")]
    outputs = [("plant.fmu", "pose.x"), ("plant.fmu", "pose.y"), ("ctrl.fmu", "residual.norm")]
    start = {("plant.fmu", k): v for k, v in INIT_PLANT.items()}
    start.update({("ctrl.fmu", k): v for k, v in INIT_CTRL.items()})
    container = build_container(fmus, links, outputs, start, tmp_path / "leader_pair.fmu", 0.01)
    res = fmpy.simulate_fmu(str(container), stop_time=STOP, output_interval=0.01)
    names = res.dtype.names
    x = res[next(n for n in names if n.endswith("plant_pose.x"))]
    y = res[next(n for n in names if n.endswith("plant_pose.y"))]
    ours = fmpy_pair
    k = min(len(x), len(ours.time))
    np.testing.assert_allclose(x[:k], ours.column("plant.pose.x")[:k], atol=0.02)
    np.testing.assert_allclose(y[:k], ours.column("plant.pose.y")[:k], atol=0.02)
    # it tracked the cart: at the end within 5 cm of the cart's position
    assert np.hypot(x[-1] - ours.column("cart.pose.x")[-1], y[-1] - ours.column("cart.pose.y")[-1]) < 0.05
    # the same container, a third-party FMU, in this project's master: it runs (its printf-style
    # log messages formatted, its status deciding), with fmpy's numbers
    from cosim_core.component import LocalFMU, describe_fmu
    from cosim_core.master import Master, run_or_raise
    from cosim_core.system import System

    _, variables = describe_fmu(container)
    xs = next(n for n in variables if n.endswith("plant_pose.x"))
    system = System("container", {}, [])
    system.add("box", str(container))
    m = Master(system, {"box": LocalFMU("box", container)}, step_size=0.01, stop=STOP, record=[("box", xs)])
    m.setup()
    try:
        res2 = run_or_raise(m)
    finally:
        m.terminate()
    k = min(len(x), len(res2.time))
    np.testing.assert_allclose(res2.column(f"box.{xs}")[:k], x[:k], rtol=0, atol=1e-9)


def _crash(path):
    import os
    import signal

    os.kill(os.getpid(), signal.SIGSEGV)


def test_a_third_party_host_that_dies_of_a_signal_is_one_error_not_our_crash():
    from cosim_core.errors import FormationError
    from orchestrator.run.thirdparty import _isolated

    with pytest.raises(FormationError, match="ecos died of signal SIGSEGV running system.ssp"):
        _isolated("ecos", _crash, "system.ssp")

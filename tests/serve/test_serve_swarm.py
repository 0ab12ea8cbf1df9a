"""Contract: ``nanoflie serve --count 3`` flies three Crazyflies in one world for cflib's Swarm.

One :class:`SimServer` steps three ``serve_cf2`` vehicles in one MuJoCo world on consecutive
CRTP ports; cflib's :class:`~cflib.crazyflie.swarm.Swarm` opens all three links, and each
vehicle's thread flies it with its own thesis PD/PID controller on its true pose, sending
roll/pitch/yaw-rate/thrust setpoints as a cflib script does. Every vehicle takes off and holds
its own hover point; the hover RMSE of each is recorded (``swarm_hover_rmse_cm``).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

pytestmark = pytest.mark.system

cflib_crtp = pytest.importorskip("cflib.crtp")

from cflib.crazyflie.swarm import CachedCfFactory, Swarm  # noqa: E402
from hil_common import SHORT_HOVER, THESIS_MOCAP_RMSE_CM, free_base_port, within  # noqa: E402

from nanoflie.core.errors import ScenarioError  # noqa: E402
from nanoflie.core.messages import PoseEstimate  # noqa: E402
from nanoflie.flight.mission import Timeline  # noqa: E402
from nanoflie.flight.sim import make_controller  # noqa: E402
from nanoflie.scenario import load_scenario  # noqa: E402
from nanoflie.serve.server import SimServer, main_serve  # noqa: E402
from nanoflie.wire.side_streams import side_ports  # noqa: E402

if not cflib_crtp.CLASSES:
    cflib_crtp.init_drivers()

COUNT = 3


@pytest.fixture(scope="module")
def swarm_server():
    base = free_base_port(count=COUNT)
    srv = SimServer(load_scenario("serve_cf2", SHORT_HOVER), port=base, count=COUNT).start()
    stop = threading.Event()
    thread = threading.Thread(target=srv.run, args=(stop,), daemon=True)
    thread.start()
    yield srv
    stop.set()
    thread.join(3.0)
    srv.close()
    assert not thread.is_alive()


def hover(server: SimServer, k: int, scf, out: dict) -> None:
    """Fly vehicle ``k`` through the short mission on its own controller; its hover errors."""
    sc = server.scenario
    v = server.vehicles[k]
    with server.lock:
        start = v.truth().p_BinW.copy()
    offset = np.array([start[0], start[1], 0.0]) - np.array([*sc.world.start_p[:2], 0.0])
    timeline = Timeline.from_scenario(sc, start - offset)
    controller = make_controller(sc)
    commander = scf.cf.commander
    errors, z_max = [], float(start[2])
    t0 = time.monotonic()
    while (t := time.monotonic() - t0) < timeline.t_end:
        with server.lock:
            _, p, q = v.truth_pose()
        if t < timeline.t_active:
            commander.send_setpoint(0, 0, 0, 0)  # the thrust-lock release
        else:
            goal = timeline.goal(t)
            goal = type(goal)(goal.p_BinW + offset, goal.yaw_rad)
            sp = controller.update(PoseEstimate(t, p, q, "truth"), goal)
            commander.send_setpoint(sp.roll_deg, sp.pitch_deg, sp.yawrate_deg_s, int(sp.thrust))
            if timeline.record_kind(t) == "hover":
                errors.append(p - goal.p_BinW)
        z_max = max(z_max, float(p[2]))
        time.sleep(0.01)
    commander.send_setpoint(0, 0, 0, 0)
    e = np.asarray(errors)
    out[k] = {
        "rmse_cm": float(np.sqrt(np.mean(np.sum(e * e, axis=1))) * 100.0),
        "rise_m": z_max - float(start[2]),
        "n": len(e),
    }


def test_cflib_swarm_takes_off_three_vehicles_in_one_world(swarm_server, tmp_path, record_property):
    srv = swarm_server
    uris = srv.uris
    ports = [int(u.rsplit(":", 1)[1]) for u in uris]
    assert ports == [ports[0] + k for k in range(COUNT)]
    assert len({id(v.data) for v in srv.vehicles}) == 1  # one world
    out: dict[int, dict] = {}
    factory = CachedCfFactory(rw_cache=str(tmp_path))
    swarm = Swarm(uris, factory=factory)
    within(10.0, swarm.open_links)
    try:
        args = {uri: [k, out] for k, uri in enumerate(uris)}
        within(20.0, swarm.parallel_safe, lambda scf, k, box: hover(srv, k, scf, box), args)
    finally:
        within(5.0, swarm.close_links)
    rmse = [out[k]["rmse_cm"] for k in range(COUNT)]
    record_property("swarm_hover_rmse_cm", rmse)
    for k in range(COUNT):
        assert out[k]["rise_m"] > 0.8, f"vehicle {k} did not take off: {out[k]}"
        assert out[k]["n"] > 150
        assert out[k]["rmse_cm"] < 3.0 * THESIS_MOCAP_RMSE_CM, (k, out[k])
    y = [float(v.truth().p_BinW[1]) for v in srv.vehicles]
    assert np.all(np.diff(y) > 0.3), "the vehicles keep their own places in the line"


def test_swarm_side_streams_do_not_collide(swarm_server):
    ports = []
    for e in swarm_server.endpoints:
        crtp = int(e.uri.rsplit(":", 1)[1])
        assert e.mocap_address[1] == side_ports(crtp)["mocap"]
        assert e.truth_address[1] == side_ports(crtp)["truth"]
        ports += [crtp, e.mocap_address[1], e.truth_address[1]]
    assert len(set(ports)) == len(ports)


def test_main_serve_count_prints_every_uri_and_refuses_bad_counts(capsys):
    assert (
        main_serve(["serve_cf2", "--port", "0", "--count", "2", "--duration", "0.2", "--fast"]) == 0
    )
    out = capsys.readouterr().out
    assert "connect cflib's Swarm to" in out and out.count("vehicle ") == 2
    with pytest.raises(ScenarioError, match="count"):
        main_serve(["serve_cf2", "--count", "0"])
    with pytest.raises(ScenarioError, match="port"):
        main_serve(["serve_cf2", "--count", "3", "--port", str(65535 - 500 - 1)])
    with pytest.raises(ScenarioError, match="pose_source.kind"):
        SimServer(load_scenario("hover_kinect"), port=0, count=2)


def _pixels_of(model, seg, root_body: int) -> int:
    """Pixels of a segmentation render that show geoms of ``root_body``'s subtree."""
    import mujoco

    from nanoflie.sim.world import World

    geom = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (seg[..., 0] >= 0)
    ids = np.unique(seg[..., 0][geom])
    mine = {int(g) for g in ids if World._in_subtree(model, int(model.geom_bodyid[g]), root_body)}
    return int(np.isin(seg[..., 0], list(mine)).sum() if mine else 0)


def test_a_vehicles_camera_sees_the_other_vehicles_of_its_world():
    import mujoco

    from nanoflie.core.rng import RandomStreams
    from nanoflie.flight.assemble import build_swarm
    from nanoflie.serve.sensors import ServeSensors

    sc = load_scenario("serve_cf2")
    vs = build_swarm(
        sc, [(0.0, -0.25, 0.0), (0.0, 0.25, 0.0)], [RandomStreams.spawn(k) for k in range(2)]
    )
    m, d = vs[0].model, vs[0].data
    cam = m.camera("cf0/pal").id
    vs[0].set_state(p_BinW=(0.0, 0.0, 1.0))
    axis = -d.cam_xmat[cam].reshape(3, 3)[:, 2]  # a MuJoCo camera looks along its -z
    with mujoco.Renderer(m, 240, 320) as renderer:
        renderer.enable_segmentation_rendering()

        def seen() -> int:
            renderer.update_scene(d, camera="cf0/pal")
            return _pixels_of(m, renderer.render(), vs[1].world.vehicle_body)

        vs[1].set_state(p_BinW=d.cam_xpos[cam] + 0.4 * axis)
        in_view = seen()
        vs[1].set_state(p_BinW=d.cam_xpos[cam] - 0.6 * axis)  # behind the camera
        behind = seen()
    assert in_view > 20 and behind == 0  # a CF2 edge-on, 0.4 m away: some 60 pixels
    # the served PAL stream of each vehicle renders that vehicle's own camera
    own = [ServeSensors(sc, v, RandomStreams.spawn(0))._own("cf/pal") for v in vs]
    assert own == ["cf0/pal", "cf1/pal"]

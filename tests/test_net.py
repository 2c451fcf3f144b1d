import subprocess
import sys
from pathlib import Path

import pytest

from densesumo.net import DEFAULT_NET_DIR, load_copies, load_geometry, net_path

REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("lanes", [2, 3])
def test_committed_nets_rebuild_identically(tmp_path, lanes):
    subprocess.run([sys.executable, str(REPO / "tools" / "make_net.py"), "--lanes", str(lanes),
                    "--out", str(tmp_path)], check=True, capture_output=True)
    built = (tmp_path / f"merge_{lanes}lane.net.xml").read_bytes()
    assert built == (DEFAULT_NET_DIR / f"merge_{lanes}lane.net.xml").read_bytes()


@pytest.mark.parametrize("lanes", [2, 3])
def test_geometry_read_from_net(lanes):
    g = load_geometry(lanes)
    assert g.lanes == lanes and g.lane_width_m == 3.0
    # lane 0 is rightmost, lanes step left by one width
    assert all(abs((b - a) - 3.0) < 1e-9 for a, b in zip(g.lane_center_y, g.lane_center_y[1:], strict=False))
    # small junction radius: lane 0 ends about 1 m before the node at x = 1000
    assert 998.0 < g.deadend_x < 1000.0
    assert g.exit_end_x == pytest.approx(1500.0)
    assert list(g.lane_of_y([g.lane_center_y[k] + 1.4 for k in range(lanes)])) == list(range(lanes))
    assert g.lane_exists(0, g.deadend_x + 1.0) == False  # noqa: E712  (numpy bool)
    assert g.lane_exists(1, g.deadend_x + 1.0) == True  # noqa: E712


def test_lane_zero_is_a_dead_end():
    import sumolib

    net = sumolib.net.readNet(str(net_path(3)))
    lanes = net.getEdge("approach").getLanes()
    assert lanes[0].getOutgoing() == []
    assert all(lane.getOutgoing() for lane in lanes[1:])


def test_missing_net_error_says_how_to_build(tmp_path):
    with pytest.raises(FileNotFoundError, match="make_net.py"):
        net_path(3, tmp_path)


def test_make_net_rejects_bad_lanes(tmp_path):
    proc = subprocess.run([sys.executable, str(REPO / "tools" / "make_net.py"), "--lanes", "4", "--out",
                           str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode != 0 and "lanes" in proc.stderr


@pytest.mark.parametrize("lanes", [2, 3])
def test_committed_copy_nets_rebuild_identically(tmp_path, lanes):
    subprocess.run([sys.executable, str(REPO / "tools" / "make_net.py"), "--lanes", str(lanes), "--copies", "16",
                    "--out", str(tmp_path)], check=True, capture_output=True)
    name = f"merge_{lanes}lane_x16.net.xml"
    assert (tmp_path / name).read_bytes() == (DEFAULT_NET_DIR / name).read_bytes()


def test_copies_are_the_road_shifted_across_and_unconnected():
    import sumolib

    copies = load_copies(3, 16)
    assert [c.y_offset_m for c in copies] == [-200.0 * k for k in range(16)]
    assert copies[0].approach == "approach" and copies[5].exit == "exit.5"
    single = sumolib.net.readNet(str(net_path(3)))
    multi = sumolib.net.readNet(str(net_path(3, copies=16)))
    for edge in ("approach", "exit"):  # copy 0 is the single road exactly
        assert [ln.getShape() for ln in multi.getEdge(edge).getLanes()] == \
            [ln.getShape() for ln in single.getEdge(edge).getLanes()]
    for c in copies:  # every copy's lane 0 is a deadend; nothing leads to another copy
        lanes = multi.getEdge(c.approach).getLanes()
        assert lanes[0].getOutgoing() == [] and all(ln.getOutgoing() for ln in lanes[1:])
        assert [e.getID() for e in multi.getEdge(c.approach).getOutgoing()] == [c.exit]
        assert multi.getEdge(c.exit).getOutgoing() == {}


def test_scenarios_in_different_copies_do_not_touch_each_other(tmp_path):
    """The premise of K scenarios in one SUMO (issue 10): the same platoon in every copy moves identically,
    bit for bit up to the copy's y offset, and disturbing one copy changes nothing in the others."""
    import libsumo as traci

    from densesumo.config import EgoConfig, ScenarioConfig
    from densesumo.sim import base_options, vtypes_xml

    types = tmp_path / "types.add.xml"
    types.write_text(vtypes_xml(ScenarioConfig(), EgoConfig()))  # the benchmark's IDM drivers: no dawdling

    def run(disturb: bool) -> dict:
        traci.start(["sumo", "-n", str(net_path(3, copies=16)), "-a", str(types), *base_options(0.2),
                     "--seed", "1"])
        try:
            for c in load_copies(3, 16)[:4]:
                traci.route.add(f"r{c.index}", [c.approach, c.exit])
                for i in range(8):
                    traci.vehicle.add(f"{c.index}.v{i}", f"r{c.index}", typeID=f"bg{i}", departSpeed="2.0",
                                      departLane="1", departPos=f"{900 - 9.0 * i:.1f}")
            for step in range(150):
                if disturb and step == 20:
                    traci.vehicle.setSpeed("1.v0", 0.0)  # the platoon's leader in copy 1 stops dead
                traci.simulationStep()
            return {vid: traci.vehicle.getPosition(vid) for vid in traci.vehicle.getIDList()}
        finally:
            traci.close()

    calm, disturbed = run(False), run(True)
    for k in (1, 2, 3):
        for i in range(8):
            x0, y0 = calm[f"0.v{i}"]
            assert calm[f"{k}.v{i}"] == (x0, y0 - 200.0 * k)
    assert disturbed["1.v3"] != calm["1.v3"]  # the disturbance acted in copy 1 …
    assert all(disturbed[v] == calm[v] for v in calm if not v.startswith("1."))  # … and only there

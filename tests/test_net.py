import subprocess
import sys
from pathlib import Path

import pytest

from densesumo.net import DEFAULT_NET_DIR, load_geometry, net_path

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

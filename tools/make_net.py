#!/usr/bin/env python3
"""Build the densesumo road network: a straight road along +x with a lane drop.

Edge ``approach`` (L lanes) is followed by edge ``exit`` (L-1 lanes). netconvert matches lanes from the
left at a lane drop, so lane 0 (rightmost) of ``approach`` gets no outgoing connection: it is the
deadend the ego must merge out of (docs/benchmark.md, "Road network"). The output is deterministic for the same
arguments.

``--copies K`` writes K unconnected copies of the road into one net, ``--copy-spacing`` metres apart
across it (copy k at y − k·spacing), so that one SUMO simulation can run K independent scenarios (issue
10): copy 0 is the single road exactly (ids ``start``, ``drop``, ``end``, ``approach``, ``exit``, same
coordinates), copy k ≥ 1 has the ids suffixed ``.k`` (``approach.3``, junction ``drop.3``). The default
spacing, 200 m, is three times the ego's 65 m view and far beyond any lane change.

    python tools/make_net.py --lanes 3 --out sumo_nets        # -> sumo_nets/merge_3lane.net.xml
    python tools/make_net.py --lanes 3 --copies 16            # -> sumo_nets/merge_3lane_x16.net.xml
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path


def net_filename(lanes: int, copies: int = 1) -> str:
    return f"merge_{lanes}lane.net.xml" if copies == 1 else f"merge_{lanes}lane_x{copies}.net.xml"


def copy_suffix(copy: int) -> str:
    """Id suffix of road copy ``copy`` (copy 0: none, the single road's ids)."""
    return "" if copy == 0 else f".{copy}"


def build_net(
    out_dir: Path,
    lanes: int = 3,
    approach_length_m: float = 1000.0,
    exit_length_m: float = 500.0,
    lane_width_m: float = 3.0,
    speed_limit_mps: float = 13.89,
    copies: int = 1,
    copy_spacing_m: float = 200.0,
) -> Path:
    """Write ``merge_<lanes>lane.net.xml`` (``merge_<lanes>lane_x<K>.net.xml`` for K copies) into ``out_dir``
    and return its path."""
    import sumolib

    if lanes not in (2, 3):
        raise ValueError(f"lanes={lanes!r}: the benchmark road has 2 or 3 lanes")
    for name, value in (
        ("approach_length_m", approach_length_m),
        ("exit_length_m", exit_length_m),
        ("lane_width_m", lane_width_m),
        ("speed_limit_mps", speed_limit_mps),
    ):
        if not value > 0:
            raise ValueError(f"{name}={value!r}: must be > 0")
    if not (isinstance(copies, int) and 1 <= copies <= 256):
        raise ValueError(f"copies={copies!r}: an integer from 1 to 256")
    if not copy_spacing_m >= lanes * lane_width_m + 130.0:
        raise ValueError(f"copy_spacing_m={copy_spacing_m!r}: copies must be more than two views (2 × 65 m) "
                         f"plus the road's width apart")
    out_dir.mkdir(parents=True, exist_ok=True)
    out = out_dir / net_filename(lanes, copies)
    x_b = approach_length_m
    x_c = approach_length_m + exit_length_m
    node_lines, edge_lines = [], []
    for k in range(copies):
        c, y = copy_suffix(k), -k * copy_spacing_m
        node_lines += [f'  <node id="start{c}" x="0.00" y="{y:.2f}" type="priority"/>\n',
                       f'  <node id="drop{c}" x="{x_b:.2f}" y="{y:.2f}" type="priority"/>\n',
                       f'  <node id="end{c}" x="{x_c:.2f}" y="{y:.2f}" type="priority"/>\n']
        edge_lines += [f'  <edge id="approach{c}" from="start{c}" to="drop{c}" numLanes="{lanes}" '
                       f'speed="{speed_limit_mps}" width="{lane_width_m}"/>\n',
                       f'  <edge id="exit{c}" from="drop{c}" to="end{c}" numLanes="{lanes - 1}" '
                       f'speed="{speed_limit_mps}" width="{lane_width_m}"/>\n']
    nodes = "<nodes>\n" + "".join(node_lines) + "</nodes>\n"
    edges = "<edges>\n" + "".join(edge_lines) + "</edges>\n"
    with tempfile.TemporaryDirectory() as tmp:
        nod = Path(tmp) / "road.nod.xml"
        edg = Path(tmp) / "road.edg.xml"
        nod.write_text(nodes)
        edg.write_text(edges)
        cmd = [
            sumolib.checkBinary("netconvert"),
            "--node-files", str(nod),
            "--edge-files", str(edg),
            "--output-file", str(out),
            "--no-turnarounds", "true",
            "--default.junctions.radius", "1",
            "--output.street-names", "false",
            # no timestamp / absolute paths in the header, so the file is byte-reproducible
            "--write-license", "false",
            "--no-warnings", "true",
        ]
        if copies > 1:  # keep the given coordinates: copy 0 must be the single road exactly
            cmd += ["--offset.disable-normalization", "true"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"netconvert failed ({proc.returncode}):\n{proc.stderr}")
    _strip_header_comment(out)
    return out


def _strip_header_comment(path: Path) -> None:
    """Drop netconvert's leading comment (it records the temp paths and the build time)."""
    text = path.read_text()
    start = text.find("<!--")
    end = text.find("-->", start)
    if start != -1 and end != -1 and start < text.find("<net"):
        text = text[:start] + text[end + 3 :].lstrip("\n")
    path.write_text(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lanes", type=int, default=3, choices=(2, 3), help="lanes on the approach edge")
    p.add_argument("--approach-length", type=float, default=1000.0, help="approach edge length (m)")
    p.add_argument("--exit-length", type=float, default=500.0, help="exit edge length (m)")
    p.add_argument("--lane-width", type=float, default=3.0, help="lane width (m)")
    p.add_argument("--speed-limit", type=float, default=13.89, help="lane speed limit (m/s)")
    p.add_argument("--copies", type=int, default=1, help="independent copies of the road in one net (K)")
    p.add_argument("--copy-spacing", type=float, default=200.0, help="distance between copies across the road (m)")
    p.add_argument("--out", type=Path, default=Path("sumo_nets"), help="output folder")
    args = p.parse_args(argv)
    try:
        path = build_net(args.out, args.lanes, args.approach_length, args.exit_length, args.lane_width,
                         args.speed_limit, args.copies, args.copy_spacing)
    except ValueError as exc:
        p.error(str(exc))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

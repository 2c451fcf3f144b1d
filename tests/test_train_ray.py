"""``densesumo train --backend ray`` on a real local Ray cluster: the same episodes as ``--backend batched`` with
the same layout, an actor killed mid-run is replaced and the run goes on, and a run resumes on either backend."""

import csv
import threading
import time

import pytest

from training.train import main

ray = pytest.importorskip("ray")
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    from densesumo.sb3 import RAY_NAMESPACE

    # address="local": a new cluster on this machine, whatever `ray start` left behind
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, namespace=RAY_NAMESPACE)
    yield
    ray.shutdown()


def episodes(run):
    """(return, length) of every finished episode, in order (the wall times left out)."""
    with (run / "monitor.csv").open() as f:
        next(f)  # SB3's JSON header line
        return [(row["r"], row["l"]) for row in csv.DictReader(f)]


def test_the_ray_backend_plays_the_batched_backends_episodes_and_resumes_on_either(cluster, tmp_path):
    batched, on_ray = tmp_path / "batched", tmp_path / "ray"
    assert main(["--preset", "smoke", "--run-dir", str(batched), "--backend", "batched", "--processes", "2"]) == 0
    assert main(["--preset", "smoke", "--run-dir", str(on_ray), "--backend", "ray", "--actors", "2"]) == 0
    got = episodes(on_ray)
    assert len(got) >= 4 and got == episodes(batched)
    assert main(["--resume", str(on_ray), "--backend", "batched", "--total-steps", "1536"]) == 0
    assert main(["--resume", str(batched), "--backend", "ray", "--total-steps", "1536"]) == 0
    assert (on_ray / "model.zip").is_file() and (batched / "model.zip").is_file()


def test_an_actor_killed_mid_run_is_replaced_and_the_run_goes_on(cluster, tmp_path, capsys):
    from ray.util import list_named_actors

    killed = []
    run = tmp_path / "run"

    def stepping() -> bool:
        """An episode has finished: the actors are up and stepping (not still starting or resetting)."""
        try:
            return len((run / "monitor.csv").read_text().splitlines()) > 2  # SB3's header line, the csv header
        except FileNotFoundError:
            return False

    def kill_one():
        deadline = time.time() + 240
        while time.time() < deadline and not killed:
            names = [n for n in list_named_actors() if n.startswith("densesumo-train-")]
            if len(names) == 2 and stepping():
                ray.kill(ray.get_actor(names[0]))
                killed.append(names[0])
            time.sleep(0.2)

    t = threading.Thread(target=kill_one, daemon=True)
    t.start()
    assert main(["--preset", "smoke", "--run-dir", str(run), "--backend", "ray", "--actors", "2",
                 "--total-steps", "6144"]) == 0
    t.join(timeout=5)
    out = capsys.readouterr().out
    assert killed, "no actor was found to kill"
    assert "worker 0 died and was replaced" in out or "worker 1 died and was replaced" in out, out[-2000:]
    assert (run / "model.zip").is_file()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_head_that_goes_away_ends_the_run_with_its_checkpoint(tmp_path):
    """`ray start --head` on this machine, a run on it through --address; the head is stopped mid-run: the run
    ends with a checkpoint and one line (exit 2), and resumes on the batched backend."""
    import os
    import re
    import shutil
    import socket
    import subprocess
    import sys

    ray_bin = shutil.which("ray", path=os.path.dirname(sys.executable)) or shutil.which("ray")
    port = _free_port()
    head = subprocess.Popen([ray_bin, "start", "--head", "--port", str(port), "--num-cpus", "2",
                             "--include-dashboard", "false", "--block"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    run = tmp_path / "run"
    try:
        deadline = time.time() + 90
        while time.time() < deadline:  # the head answers on its port
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.5)
        env = {**os.environ, "DENSESUMO_RAY_TIMEOUT_S": "20"}
        train = subprocess.Popen([sys.executable, "-m", "densesumo", "train", "--preset", "smoke", "--total-steps",
                                  "200000", "--backend", "ray", "--actors", "2", "--address", f"127.0.0.1:{port}",
                                  "--run-dir", str(run)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True)
        deadline = time.time() + 240
        while time.time() < deadline and not list((run / "checkpoints").glob("model_*.zip")):
            time.sleep(1)
        assert list((run / "checkpoints").glob("model_*.zip")), "the run made no checkpoint on the cluster"
        before = {p.name for p in (run / "checkpoints").glob("model_*.zip")}
    finally:
        head.terminate()  # the head goes away (with --block, its processes with it)
        head.wait(timeout=60)
    out, err = train.communicate(timeout=300)
    assert train.returncode == 2, (out[-1500:], err[-1500:])
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("densesumo train:")]
    assert len(lines) == 1 and "Ray cluster" in lines[0], err[-1500:]
    steps = int(re.findall(r"interrupted: checkpoint at (\d+) steps", out)[-1])
    assert f"model_{steps}_steps.zip" not in before and (run / "checkpoints" / f"model_{steps}_steps.zip").is_file()
    assert main(["--resume", str(run), "--backend", "batched", "--total-steps", str(steps + 512)]) == 0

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

    def kill_one():
        deadline = time.time() + 120
        while time.time() < deadline and not killed:
            names = [n for n in list_named_actors() if n.startswith("densesumo-train-")]
            if len(names) == 2:
                time.sleep(3.0)  # mid-run: the actors are stepping
                ray.kill(ray.get_actor(names[0]))
                killed.append(names[0])
            time.sleep(0.2)

    t = threading.Thread(target=kill_one, daemon=True)
    t.start()
    run = tmp_path / "run"
    assert main(["--preset", "smoke", "--run-dir", str(run), "--backend", "ray", "--actors", "2",
                 "--total-steps", "6144"]) == 0
    t.join(timeout=5)
    out = capsys.readouterr().out
    assert killed, "no actor was found to kill"
    assert "worker 0 died and was replaced" in out or "worker 1 died and was replaced" in out, out[-2000:]
    assert (run / "model.zip").is_file()

"""Golden trajectory hashes (densesumo.golden): the committed expected episodes of this benchmark version.

A refactor keeps them; a change of the benchmark writes new ones (``python tools/golden_hashes.py --write``)
and bumps ``densesumo.BENCHMARK_VERSION``.
"""

import json
from pathlib import Path

import pytest

from densesumo import BENCHMARK_VERSION, golden

EXPECTED = json.loads((Path(__file__).parent / "golden_hashes.json").read_text())


def test_the_hashes_are_of_this_benchmark_version():
    assert EXPECTED["benchmark_version"] == BENCHMARK_VERSION
    assert set(EXPECTED["hashes"]) == set(golden.CASES) | set(golden.VECTOR_OF)


@pytest.mark.parametrize("case", sorted(golden.CASES))
def test_single_env_episodes_are_the_committed_ones(case):
    assert golden.single_env_hash(case) == EXPECTED["hashes"][case]


@pytest.mark.parametrize("case", sorted(golden.VECTOR_OF))
def test_vector_env_slots_play_the_single_envs_episodes(case):
    got = golden.vector_env_hash(case)
    assert got == EXPECTED["hashes"][case] == EXPECTED["hashes"][golden.VECTOR_OF[case]]

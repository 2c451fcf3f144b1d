"""densesumo: the dense-traffic merging benchmark of Saxena et al. (ICRA 2020) with SUMO traffic.

``import densesumo`` registers the Gymnasium env ``densesumo/DenseMerge-v0`` and the vector env
``densesumo/DenseMergeVec-v0`` (K scenarios in one SUMO: ``gymnasium.make_vec(VEC_ENV_ID, num_envs=K)``).
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"
BENCHMARK_VERSION = 3
"""Which episodes a seed gives. A result folder or recording made with another version holds other episodes
and is never resumed with this one (``densesumo evaluate``, ``densesumo record`` refuse it).

- 1: the calibrated benchmark (docs/benchmark.md, "Difficulty fingerprint"), until 2026-12-15: the first frame
  came after one SUMO step in which the traffic moved and the ego was held in place; folders without a version
  are version 1.
- 2: the first frame is the scene as placed, at t = 0; the traffic's first move is the ego's first step
  (issue 10: a reset needs no SUMO step). Same distributions, other realizations.
- 3: SUMO's ballistic position update (a car moves by the mean of its old and new speed × dt, as the authors'
  point masses; a car braking to a stop within a step covers v·dt/2 where Euler moved it 0), so the dense
  start kills as many episodes as the authors' (5.0 %); evaluation episodes run until the strict rule ends
  them and every success rule is decided from that one run (``densesumo.episode``). CHANGELOG.md.
"""
ENV_ID = "densesumo/DenseMerge-v0"
VEC_ENV_ID = "densesumo/DenseMergeVec-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="densesumo.env:DenseMergeEnv")
if VEC_ENV_ID not in registry:
    register(id=VEC_ENV_ID, vector_entry_point="densesumo.vector:DenseMergeVecEnv")

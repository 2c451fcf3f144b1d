"""densesumo: the dense-traffic merging benchmark of Saxena et al. (ICRA 2020) with SUMO traffic.

``import densesumo`` registers the Gymnasium env ``densesumo/DenseMerge-v0`` and the vector env
``densesumo/DenseMergeVec-v0`` (K scenarios in one SUMO: ``gymnasium.make_vec(VEC_ENV_ID, num_envs=K)``).
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"
ENV_ID = "densesumo/DenseMerge-v0"
VEC_ENV_ID = "densesumo/DenseMergeVec-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="densesumo.env:DenseMergeEnv")
if VEC_ENV_ID not in registry:
    register(id=VEC_ENV_ID, vector_entry_point="densesumo.vector:DenseMergeVecEnv")

"""densesumo: the dense-traffic merging benchmark of Saxena et al. (ICRA 2020) with SUMO traffic.

``import densesumo`` registers the Gymnasium env ``densesumo/DenseMerge-v0``.
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"
ENV_ID = "densesumo/DenseMerge-v0"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="densesumo.env:DenseMergeEnv")

"""hindex_rl: Adroit tasks from pixels, demonstrations, and DAPG on any hindex_repr encoder.

Importing ``hindex_rl.envs`` selects a headless GL backend (EGL with a GPU, OSMesa on CPU)
unless ``MUJOCO_GL`` is set.
"""

from hindex_repr import __version__

__all__ = ["__version__"]

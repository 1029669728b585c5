"""The vectorised NumPy twin of ``gpbppo``'s gathering environment, for the PyTorch peer.

It lives in the package now (``gpbppo.envs.gathering.numpy_env``, where the Gymnasium face
uses its single-env sibling); this module keeps the peer's and the benchmarks' import
``from numpy_gathering import NumpyGathering`` working. Its tests:
``tests/benchmarks/test_numpy_peer_env.py`` and ``tests/envs/test_numpy_env.py``.
"""

from gpbppo.envs.gathering.numpy_env import DIRECTIONS, NUM_ACTIONS, NumpyGathering

__all__ = ["DIRECTIONS", "NUM_ACTIONS", "NumpyGathering"]

"""Per-env random streams for a sampled policy, restarted at every episode.

Why per env: with one generator for the batch, env 1's samples would depend on how many other
envs drew before it and on when they were reset, so a masked reset of env 0 would change env 1
and ``reset(mask)`` would not be a fresh episode (`check_estimator` tests both). Each env owns
a generator that `reset` discards; the next draw seeds a new one from the base seed and

* ``"episode"``: a digest of the episode's first observation, so distinct episodes draw
  distinct noise and an episode's noise does not depend on its slot or on `n_envs` (as
  `TaskEnv.seeds_per_env` makes episodes independent of the batch), or
* ``"slot"``: the env index, so every episode in slot i draws the same noise sequence.

Either way the output is a function of the inputs since the last reset, as the estimator
contract asks.
"""

from __future__ import annotations

import hashlib

import numpy as np

from .config import StreamKey


class EnvStreams:
    """One `numpy.random.Generator` per env, re-seeded at the env's next draw after a reset."""

    def __init__(self, seed: int, key: StreamKey = "episode") -> None:
        self.seed = int(seed)
        self.key: StreamKey = key
        self._rngs: list[np.random.Generator | None] = []

    def reset(self, n_envs: int | None = None, mask: np.ndarray | None = None) -> None:
        """Restart every env's stream (resizing to `n_envs`), or those of the envs in `mask`."""
        if n_envs is not None:
            self._rngs = [None] * int(n_envs)
            return
        for i in np.flatnonzero(np.asarray(mask, dtype=bool)) if mask is not None else []:
            self._rngs[i] = None
        if mask is None:
            self._rngs = [None] * len(self._rngs)

    def generator(self, env: int, obs_row: np.ndarray) -> np.random.Generator:
        """Env `env`'s generator; `obs_row` `(29,)` seeds it when the episode just began."""
        rng = self._rngs[env]
        if rng is None:
            if self.key == "episode":
                digest = hashlib.sha256(np.ascontiguousarray(obs_row, np.float64).tobytes())
                words = np.frombuffer(digest.digest()[:16], dtype=np.uint32)
                seq = np.random.SeedSequence([self.seed, *words.tolist()])
            else:
                seq = np.random.SeedSequence(self.seed, spawn_key=(env,))
            rng = np.random.default_rng(seq)
            self._rngs[env] = rng
        return rng

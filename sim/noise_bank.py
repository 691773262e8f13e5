"""Pre-drawn sensor noise for a simulated camera (:meth:`sim.camera.TagRenderer.render`)."""

from __future__ import annotations

import numpy as np

from cubix_mission.errors import ConfigError

__all__ = ["NoiseBank"]


class NoiseBank:
    """Sensor noise for one camera, drawn once and reused frame after frame.

    At construction the bank draws ``count`` Gaussian images of
    ``(height + pad) x (width + pad)`` samples, each ``sigma`` grey levels,
    from ``rng``; :meth:`next` then draws one bank index and a ``(dy, dx)``
    offset in ``[0, pad]`` from the same ``rng`` and returns that crop (a
    view, no copy). One generator therefore gives one sequence of noise
    images: same seed, same frames. Each pixel's noise is N(0, sigma^2); two
    frames share a noise pattern (shifted) only when they pick the same bank
    image, about ``1 / count`` of frame pairs, and the same pattern at the
    same place once in ``count (pad + 1)^2``.

    Args:
        rng: the camera's noise stream (drawn from here on).
        shape: ``(height, width)`` of the images [px].
        sigma: noise standard deviation [grey levels].
        count: images in the bank.
        pad: extra rows and columns of each image (the range of the offset) [px].
    """

    def __init__(
        self,
        rng: np.random.Generator,
        shape: tuple[int, int],
        sigma: float,
        count: int = 4,
        pad: int = 16,
    ) -> None:
        if count < 1 or pad < 0:
            raise ConfigError(f"NoiseBank needs count >= 1 and pad >= 0, got {count}, {pad}")
        self.rng = rng
        self.shape = (int(shape[0]), int(shape[1]))
        self.sigma = float(sigma)
        self.pad = int(pad)
        h, w = self.shape
        self.images = rng.standard_normal((count, h + pad, w + pad), dtype=np.float32)
        self.images *= np.float32(sigma)

    def next(self) -> np.ndarray:
        """The next (height, width) float32 noise image [grey levels] (a view into the bank)."""
        k, dy, dx = self.rng.integers(0, (len(self.images), self.pad + 1, self.pad + 1))
        h, w = self.shape
        return self.images[k, dy : dy + h, dx : dx + w]

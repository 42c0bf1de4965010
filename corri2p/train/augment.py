"""Colour jitter in torch (the protocol's training augmentation; torchvision is unavailable).

Per image, factors ``b, c, s ~ U(1 - x, 1 + x)`` and a hue shift ``h ~ U(-hue, hue)`` (in
turns), applied in the order brightness, contrast, saturation, hue (torchvision draws a random
order): ``I <- clip(b I)``; ``I <- clip(c I + (1 - c) mean(gray(I)))``;
``I <- clip(s I + (1 - s) gray(I))``; hue rotated in HSV. Input and output (B, 3, H, W) in [0, 1].
"""

from __future__ import annotations

import torch

__all__ = ["color_jitter", "rgb_to_hsv", "hsv_to_rgb"]


def _gray(img: torch.Tensor) -> torch.Tensor:
    return (0.299 * img[:, 0] + 0.587 * img[:, 1] + 0.114 * img[:, 2])[:, None]


def rgb_to_hsv(img: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) RGB in [0, 1] -> HSV with hue in [0, 1)."""
    r, g, b = img.unbind(1)
    maxc, _ = img.max(dim=1)
    minc, _ = img.min(dim=1)
    delta = maxc - minc
    s = torch.where(maxc > 0, delta / maxc.clamp(min=1e-12), torch.zeros_like(maxc))
    d = delta.clamp(min=1e-12)
    rc, gc, bc = (maxc - r) / d, (maxc - g) / d, (maxc - b) / d
    h = torch.where(maxc == r, bc - gc, torch.where(maxc == g, 2.0 + rc - bc, 4.0 + gc - rc))
    h = torch.where(delta > 0, (h / 6.0) % 1.0, torch.zeros_like(h))
    return torch.stack((h, s, maxc), dim=1)


def hsv_to_rgb(hsv: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`rgb_to_hsv`."""
    h, s, v = hsv.unbind(1)
    i = torch.floor(h * 6.0)
    f = h * 6.0 - i
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    i = i.long() % 6
    r = torch.stack((v, q, p, p, t, v), 1).gather(1, i[:, None])
    g = torch.stack((t, v, v, q, p, p), 1).gather(1, i[:, None])
    b = torch.stack((p, p, t, v, v, q), 1).gather(1, i[:, None])
    return torch.cat((r, g, b), dim=1)


def color_jitter(img: torch.Tensor, generator: torch.Generator | None = None,
                 brightness: float = 0.2, contrast: float = 0.2, saturation: float = 0.2,
                 hue: float = 0.1) -> torch.Tensor:
    """Random colour jitter of a batch (see module doc); ``generator`` on the CPU."""
    B = img.shape[0]

    def draw(lo: float, hi: float) -> torch.Tensor:
        u = torch.rand(B, generator=generator)
        return (lo + (hi - lo) * u).to(img.device, img.dtype)[:, None, None, None]

    out = img
    if brightness > 0:
        out = (out * draw(1 - brightness, 1 + brightness)).clamp(0, 1)
    if contrast > 0:
        c = draw(1 - contrast, 1 + contrast)
        m = _gray(out).mean(dim=(1, 2, 3), keepdim=True)
        out = (c * out + (1 - c) * m).clamp(0, 1)
    if saturation > 0:
        s = draw(1 - saturation, 1 + saturation)
        out = (s * out + (1 - s) * _gray(out)).clamp(0, 1)
    if hue > 0:
        hsv = rgb_to_hsv(out)
        shift = draw(-hue, hue)[:, 0]
        hsv = torch.stack(((hsv[:, 0] + shift) % 1.0, hsv[:, 1], hsv[:, 2]), dim=1)
        out = hsv_to_rgb(hsv).clamp(0, 1)
    return out

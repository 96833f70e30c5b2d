"""Figures: value and policy surfaces over a 2-D state, learning curves, pendulum frames.

Figures use whatever matplotlib backend is active (inline in notebooks, Agg headless). The surfaces are the critic and actor
surfaces of deck 000 slide 55: V(x) = max_u Q(x, u) and h(x) = argmax_u Q(x, u) over a grid of
(angle, velocity).
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import matplotlib.pyplot as plt
import numpy as np
import torch


def state_grid(
    low, high, points: int | Sequence[int] = 61
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A grid over a 2-D box: (axis0 [P0], axis1 [P1], states [P1, P0, 2]) with axis0 varying along columns."""
    low = torch.as_tensor(low, dtype=torch.float32).reshape(-1)
    high = torch.as_tensor(high, dtype=torch.float32).reshape(-1)
    if low.numel() != 2:
        raise ValueError(f"state_grid needs a 2-D box, got {low.numel()} dimensions")
    p0, p1 = (points, points) if isinstance(points, int) else points
    axis0 = torch.linspace(float(low[0]), float(high[0]), int(p0))
    axis1 = torch.linspace(float(low[1]), float(high[1]), int(p1))
    grid1, grid0 = torch.meshgrid(axis1, axis0, indexing="ij")
    return axis0, axis1, torch.stack([grid0, grid1], -1)


def value_policy_figure(
    axis0,
    axis1,
    value,
    policy,
    *,
    names=("theta", "thetadot"),
    policy_label: str = "u",
    title: str | None = None,
    labels: tuple[str, str] | None = None,
):
    """Two heat maps side by side: the value (critic) and the action (actor) over a 2-D state;
    ``labels`` default to Q-learning's (max_u Q(x, u), greedy u)."""
    extent = [float(axis0[0]), float(axis0[-1]), float(axis1[0]), float(axis1[-1])]
    fig, (ax_v, ax_h) = plt.subplots(1, 2, figsize=(9, 3.6), constrained_layout=True)
    value_label, action_label = labels or ("max_u Q(x, u)", f"greedy {policy_label}")
    for ax, data, label, cmap in (
        (ax_v, value, value_label, "viridis"),
        (ax_h, policy, action_label, "coolwarm"),
    ):
        image = ax.imshow(np.asarray(data), origin="lower", aspect="auto", extent=extent, cmap=cmap)
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_title(label)
        fig.colorbar(image, ax=ax)
    if title:
        fig.suptitle(title)
    return fig


def learning_curve_figure(
    curves: dict[str, tuple[Sequence[float], Sequence[float]]],
    *,
    xlabel: str = "env steps",
    ylabel: str = "eval return",
    band: dict | None = None,
):
    """Lines ``name -> (x, y)``; ``band`` optionally maps a name to (x, low, high) for a shaded interval."""
    fig, ax = plt.subplots(figsize=(6, 3.6), constrained_layout=True)
    for name, (x, y) in curves.items():
        ax.plot(x, y, label=name)
        if band and name in band:
            bx, low, high = band[name]
            ax.fill_between(bx, low, high, alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if len(curves) > 1:
        ax.legend()
    return fig


def trajectory_figure(signals: dict[str, np.ndarray], *, dt: float | None = None, title: str | None = None):
    """One episode's signals ``name -> [T]`` stacked against time (deck 000 slide 56: states and
    the control input); the x axis is seconds when ``dt`` is given, else steps."""
    fig, axes = plt.subplots(
        len(signals), 1, figsize=(6, 1.3 * len(signals) + 0.6), sharex=True, squeeze=False
    )
    for ax, (name, values) in zip(axes[:, 0], signals.items(), strict=True):
        values = np.asarray(values)
        x = np.arange(values.shape[0]) * (dt if dt else 1.0)
        ax.plot(x, values, lw=1.2)
        ax.set_ylabel(name, rotation=0, ha="right", va="center")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)" if dt else "step")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def figure_to_array(fig) -> np.ndarray:
    """RGB uint8 [H, W, 3] of a figure (closes it)."""
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def pendulum_frames(theta, size: int = 64, upright_zero: bool = True) -> np.ndarray:
    """Frames [T, 3, H, W] uint8 of a pendulum drawn at angles ``theta`` [T] (0 = upright).

    A rasterized rod from the centre with a dark bob; no renderer or display needed.
    """
    theta = np.asarray(theta, dtype=np.float32).reshape(-1)
    coords = (np.arange(size, dtype=np.float32) + 0.5) / size * 2.0 - 1.0
    xx, yy = np.meshgrid(coords, -coords)
    length = 0.8
    tip_x = length * np.sin(theta)[:, None, None]
    tip_y = (length if upright_zero else -length) * np.cos(theta)[:, None, None]
    along = np.clip((xx * tip_x + yy * tip_y) / (length**2), 0.0, 1.0)
    dist_rod = np.hypot(xx - along * tip_x, yy - along * tip_y)
    dist_bob = np.hypot(xx - tip_x, yy - tip_y)
    frames = np.full((theta.size, size, size, 3), 255, dtype=np.uint8)
    rod = dist_rod < 0.06
    frames[rod] = (204, 77, 77)
    frames[dist_bob < 0.12] = (80, 30, 30)
    frames[:, np.hypot(xx, yy) < 0.05] = (40, 40, 40)
    return frames.transpose(0, 3, 1, 2)


def gif_bytes(frames: np.ndarray, fps: int) -> bytes:
    """An animated GIF of ``frames`` [T, 3, H, W] uint8, looping, ``fps`` frames per second.

    One 256-colour palette for the whole clip (median cut over a mosaic of up to 16 of its frames,
    each frame mapped to it without dithering): what TensorBoard's ``add_video`` writes, without
    moviepy's per-frame quantization (a 200-frame episode: about 0.1 s instead of 1-2 s).
    """
    from PIL import Image

    frames = np.ascontiguousarray(np.asarray(frames, dtype=np.uint8).transpose(0, 2, 3, 1))
    sample = frames[:: max(1, len(frames) // 16)]
    palette = Image.fromarray(np.concatenate(list(sample), axis=0)).quantize(
        colors=256, method=Image.Quantize.MEDIANCUT
    )
    images = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    buffer = io.BytesIO()
    images[0].save(
        buffer, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
    )
    return buffer.getvalue()

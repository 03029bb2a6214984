"""Gaussians on the workspace: their cosine coefficients by quadrature, and their values on a
grid (the EE and DD terms of `agents.targets`).

Quadrature. The Gaussian groups are separable, so their phi_k need no 2-D grid:
int G F_k = (1/h_k) I_x(k1) I_y(k2) with 1-D integrals I(k) = int_0^L g(x) cos(k pi x / L) dx
done by composite 16-point Gauss-Legendre on the part of [0, L] within 40 sd of the centre
(the Gaussian underflows to 0 beyond), panels no wider than 2 sd nor a half wavelength of the
highest mode. Measured max abs error over phi_k, K = 10, on the paper's targets (uniform;
bimodal; ee-dd):

- against the same rule with 4x more panels: <= 1e-15;
- against a brute-force midpoint projection of phi on a 2000 x 2000 grid, Richardson-
  extrapolated with 1000 x 1000: <= 9e-13 on [0, 1]^2, <= 8e-11 on [0, 1] x [0, 0.6];
- for comparison, a plain midpoint projection at 100 x 100 would be off by 1.4e-5.
"""

from __future__ import annotations

import math

import numpy as np

from agents.basis import CosineBasis, FloatArray

# np.polynomial.legendre.leggauss(16), to the bit (tests/agents/test_gaussians.py checks):
# importing numpy.polynomial for them cost every daemon 0.7 MB of RSS.
GL_NODES = np.array(
    [
        -0.9894009349916499, -0.9445750230732326, -0.8656312023878318, -0.755404408355003,
        -0.6178762444026438, -0.45801677765722737, -0.2816035507792589, -0.09501250983763744,
        0.09501250983763744, 0.2816035507792589, 0.45801677765722737, 0.6178762444026438,
        0.755404408355003, 0.8656312023878318, 0.9445750230732326, 0.9894009349916499,
    ]
)  # fmt: skip
GL_WEIGHTS = np.array(
    [
        0.027152459411754176, 0.062253523938647456, 0.0951585116824926, 0.12462897125553407,
        0.1495959888165767, 0.16915651939500265, 0.18260341504492364, 0.18945061045506864,
        0.18945061045506864, 0.18260341504492364, 0.16915651939500265, 0.1495959888165767,
        0.12462897125553407, 0.0951585116824926, 0.062253523938647456, 0.027152459411754176,
    ]
)  # fmt: skip
_HALF_WIDTH_SD = 40.0  # exp(-40^2 / 2) underflows to exactly 0 in float64
_PANEL_SD = 2.0


def gaussian_axis_integrals(
    center: float, variance: float, length: float, wave: FloatArray, refine: int = 1
) -> FloatArray:
    """I(k) = int_0^L exp(-(x - c)^2 / (2 var)) cos(wave_k x) dx for each wave number: -> (K,).

    Composite 16-point Gauss-Legendre over [c - 40 sd, c + 40 sd] clipped to [0, L], panels no
    wider than 2 sd or half a wavelength of the highest mode, each divided further by `refine`
    (for convergence checks). Rounding-level accurate for any variance > 0.
    """
    sd = math.sqrt(variance)
    lo = max(0.0, center - _HALF_WIDTH_SD * sd)
    hi = min(length, center + _HALF_WIDTH_SD * sd)
    if hi <= lo:
        return np.zeros(wave.shape)
    top = float(np.max(wave)) if wave.size else 0.0
    width = min(_PANEL_SD * sd, math.pi / top if top > 0 else length)
    panels = max(1, math.ceil((hi - lo) / width)) * refine
    edges = np.linspace(lo, hi, panels + 1)
    half = 0.5 * np.diff(edges)
    mid = edges[:-1] + half
    nodes = (mid[:, None] + half[:, None] * GL_NODES).ravel()
    weights = (half[:, None] * GL_WEIGHTS).ravel()
    values = np.exp(-0.5 * (nodes - center) ** 2 / variance) * weights
    return np.cos(np.outer(wave, nodes)) @ values


def gaussian_coefficients(
    basis: CosineBasis, center: tuple[float, float], sigma: tuple[float, float], refine: int = 1
) -> tuple[FloatArray, float]:
    """int G F_k over the workspace for G with peak 1, and int G: -> ((K, K), float)."""
    ix = gaussian_axis_integrals(center[0], sigma[0], basis.lengths[0], basis.wave[0], refine)
    iy = gaussian_axis_integrals(center[1], sigma[1], basis.lengths[1], basis.wave[1], refine)
    return np.outer(ix, iy) / basis.norms, float(ix[0] * iy[0])


def gaussian_grid(
    gx: FloatArray, gy: FloatArray, center: tuple[float, float], sigma: tuple[float, float]
) -> FloatArray:
    """G at grid points as an outer product of per-axis exponentials: (G1,), (G2,) -> (G1, G2)."""
    ex = np.exp(-0.5 * (gx - center[0]) ** 2 / sigma[0])
    ey = np.exp(-0.5 * (gy - center[1]) ** 2 / sigma[1])
    return np.outer(ex, ey)

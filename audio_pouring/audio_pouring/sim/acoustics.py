# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Acoustic transfer of the air column.

A lossy transmission line (Webster horn by cylindrical segments), closed at
the liquid, radiating at an unflanged mouth.

For a uniform pipe it resonates at (2k-1) c / 4(L + 0.6133 R), the relation in
core.physics; for tapers and necks it gives the shifted resonances (and a
bottle's Helmholtz mode) that the simple formula misses.
"""

import numpy as np

END_CORRECTION = 0.6133  # Levine & Schwinger, unflanged pipe; DESIGN.md rounds it to 0.62


def air_column_response(freqs, segments, c=343.0, wall_loss=1.0, extra_damping=0.0):
    """
    Complex pressure response at the mouth to a volume source at the liquid surface.

    freqs: (F,) Hz. segments: [(length, radius), ...] from the liquid surface up.
    wall_loss scales the Kirchhoff boundary-layer loss; extra_damping adds a
    loss proportional to frequency (foam, a rough stream, a wet wall).
    """
    f = np.maximum(np.asarray(freqs, float), 1.0)
    k = 2 * np.pi * f / c
    m11 = np.ones_like(k, dtype=complex)
    m12 = np.zeros_like(m11)
    m21 = np.zeros_like(m11)
    m22 = np.ones_like(m11)
    for length, radius in segments:
        area = np.pi * radius * radius
        alpha = wall_loss * 3e-5 * np.sqrt(f) / radius + extra_damping * k
        g = (alpha + 1j * k) * length
        ch, sh = np.cosh(g), np.sinh(g)
        z = 1.0 / area  # characteristic impedance / (rho c)
        a11, a12, a21, a22 = ch, z * sh, sh / z, ch
        m11, m12, m21, m22 = (
            m11 * a11 + m12 * a21,
            m11 * a12 + m12 * a22,
            m21 * a11 + m22 * a21,
            m21 * a12 + m22 * a22,
        )
    r_m = segments[-1][1]
    area_m = np.pi * r_m * r_m
    kr = k * r_m
    z_rad = (kr * kr / 4 + 1j * END_CORRECTION * kr) / area_m
    u_mouth = 1.0 / (m21 * z_rad + m22)  # volume velocity at the mouth per unit source
    return 1j * f / 1000.0 * u_mouth  # far-field pressure ~ j omega U


def wall_mode_response(freqs, f_wall, q_wall):
    """Model a container wall mode as a second-order resonance (unit peak)."""
    f = np.asarray(freqs, float)
    return 1.0 / (1.0 + 1j * q_wall * (f / f_wall - f_wall / np.maximum(f, 1.0)))

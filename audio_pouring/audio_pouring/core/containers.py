# Copyright 2026 audio_pouring team
# SPDX-License-Identifier: MIT
"""
Container geometry: an axisymmetric inner profile, volume <-> level <-> H_a.

A profile is a list of (height, radius) points from the inside bottom to the
mouth, in metres, joined by straight lines (frustums). That covers cylinders,
tapered cups, mugs and bottles with a neck. A scale calibration (the paper
fits a quadratic to ~15 weight/height pairs per container) turns the weight
of liquid into H_a where the profile is not known well enough; without one,
the weight goes through the profile (grams / density = volume).
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

# Beyond these a profile is not a container a UR5 pours into: most likely millimetres
MAX_HEIGHT_M, MAX_RADIUS_M = 1.0, 0.3


@dataclass(frozen=True)
class Container:
    name: str
    profile: tuple  # ((height_m, radius_m), ...) from the bottom up; heights increasing
    calibration: tuple = ()  # ((grams of liquid, H_a m), ...): >= 3 pairs, fitted quadratic

    def __post_init__(self):
        pts = np.asarray(self.profile, float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(
                f'container {self.name!r}: profile needs >= 2 (height, radius) points'
            )
        if pts[0, 0] != 0.0 or np.any(np.diff(pts[:, 0]) <= 0):
            raise ValueError(f'container {self.name!r}: heights must start at 0 and increase')
        if np.any(pts[:, 1] <= 0):
            raise ValueError(f'container {self.name!r}: radii must be positive')
        if pts[-1, 0] > MAX_HEIGHT_M or np.any(pts[:, 1] > MAX_RADIUS_M):
            raise ValueError(
                f'container {self.name!r}: {pts[-1, 0]:g} high, radius up to '
                f'{pts[:, 1].max():g}: profiles are in metres (is this millimetres?)'
            )
        if self.calibration and (np.ndim(self.calibration) != 2 or len(self.calibration) < 3):
            raise ValueError(
                f'container {self.name!r}: calibration needs >= 3 [grams, air_column_m] pairs'
            )

    def air_column_for_weight(self, grams, density_g_ml=1.0):
        """H_a (m) with this much liquid in: the calibration fit, else the profile."""
        grams = np.asarray(grams, float)
        if self.calibration:
            w, h = np.asarray(self.calibration, float).T
            return np.clip(np.polyval(np.polyfit(w, h, 2), grams), 0.0, self.height)
        return self.air_column_for_volume(grams / density_g_ml * 1e-6)

    @property
    def height(self) -> float:
        return float(self.profile[-1][0])

    @property
    def mouth_radius(self) -> float:
        return float(self.profile[-1][1])

    def radius_at(self, h):
        pts = np.asarray(self.profile, float)
        return np.interp(h, pts[:, 0], pts[:, 1])

    def cross_section(self, h_a) -> float:
        """Return the area (m^2) of the liquid's surface under an air column of h_a (m)."""
        level = min(max(self.height - float(h_a), 0.0), self.height)
        return float(np.pi * self.radius_at(level) ** 2)

    def volume_below(self, h):
        """Liquid volume (m^3) when filled to level h (m above the inside bottom)."""
        pts = np.asarray(self.profile, float)
        h = np.clip(np.asarray(h, float), 0.0, self.height)
        total = np.zeros_like(h)
        for (h0, r0), (h1, r1) in zip(pts[:-1], pts[1:]):
            top = np.clip(h, h0, h1)
            rt = r0 + (r1 - r0) * (top - h0) / (h1 - h0)
            total += np.pi * (top - h0) * (r0 * r0 + r0 * rt + rt * rt) / 3.0
        return total if total.ndim else float(total)

    @property
    def capacity(self) -> float:
        return float(self.volume_below(self.height))

    def level_for_volume(self, v):
        """Inverse of volume_below, by interpolation on a fine table (monotone)."""
        hs = np.linspace(0.0, self.height, 2001)
        return np.interp(v, self.volume_below(hs), hs)

    def air_column_for_volume(self, v):
        return self.height - self.level_for_volume(v)

    def volume_for_air_column(self, h_a):
        return self.volume_below(self.height - np.asarray(h_a, float))

    def air_column_segments(self, level: float, max_segment: float = 0.01):
        """
        (length_m, radius_m) cylinders from the liquid surface up to the mouth.

        Conical parts are cut into pieces no longer than max_segment so that the
        transmission-line model follows the taper; straight parts stay whole.
        """
        pts = np.asarray(self.profile, float)
        segs = []
        for (h0, r0), (h1, r1) in zip(pts[:-1], pts[1:]):
            if h1 <= level:
                continue
            lo = max(h0, level)
            r_lo = r0 + (r1 - r0) * (lo - h0) / (h1 - h0)
            n = 1 if r0 == r1 else max(1, int(np.ceil((h1 - lo) / max_segment)))
            edges = np.linspace(lo, h1, n + 1)
            radii = np.interp(edges, [lo, h1], [r_lo, r1])
            for a, b, ra, rb in zip(edges[:-1], edges[1:], radii[:-1], radii[1:]):
                segs.append((b - a, 0.5 * (ra + rb)))
        return segs


def cylinder(name, height, radius):
    return Container(name, ((0.0, radius), (height, radius)))


def tapered(name, height, r_bottom, r_top):
    return Container(name, ((0.0, r_bottom), (height, r_top)))


def bottle(name, height, r_body, r_neck, shoulder_h, neck_start_h):
    return Container(
        name, ((0.0, r_body), (shoulder_h, r_body), (neck_start_h, r_neck), (height, r_neck))
    )


def unknown_container(containers: dict, name: str):
    """None if name is a profile in containers, else the reason it is not."""
    if name in containers:
        return None
    return f'container {name!r} is not in the containers file (known: {sorted(containers)})'


def load_containers(path) -> dict:
    """config/containers.yaml -> {name: Container}."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:  # a typo in a hand-edited profile: say where
        raise ValueError(f'{path}: not valid YAML: {exc}') from exc
    if not isinstance(data, dict) or not isinstance(data.get('containers'), dict):
        raise ValueError(f'{path}: expected a top-level "containers" mapping of name: profile')
    out = {}
    for name, spec in data['containers'].items():
        try:
            out[name] = Container(
                name,
                tuple(tuple(map(float, p)) for p in spec['profile']),
                tuple(tuple(map(float, p)) for p in spec.get('calibration', ())),
            )
        except (KeyError, TypeError, AttributeError) as exc:  # (a list or a number for spec)
            raise ValueError(
                f'{path}: container {name!r} needs a "profile" of [height, radius] pairs'
            ) from exc
    return out

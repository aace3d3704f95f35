"""`vpbi modes`: a case's bridge written out in the format ``bridge.model = "modal"`` reads
(README "Bridges from a modes file"): the mode shapes at sample points, scaled to unit
modal mass (φᵀMφ = 1), the static influence lines at the default output points, and the
[bridge] keys that read them back. SI units; shapes and deflections positive downward."""

from __future__ import annotations

import itertools
import math

import numpy as np
import tomli_w

PER_SPAN = 240  # sample intervals between consecutive supports: even (mid-spans are
# samples) and a multiple of the FE beam's default 24 elements per span (so are its nodes)


def sample_points(bridge, per_span: int) -> np.ndarray:
    """x [m]: ``per_span`` equal intervals between consecutive breakpoints, the deck ends
    and the supports (a model without ``supports`` is taken as supported at its ends)."""
    L = float(bridge.length)
    supports = np.asarray(getattr(bridge, "supports", (0.0, L)), dtype=float)
    ends = np.unique(np.concatenate([[0.0, L], supports[(supports >= 0) & (supports <= L)]]))
    pieces = [np.linspace(a, b, per_span + 1)[:-1] for a, b in itertools.pairwise(ends)]
    return np.concatenate(pieces + [[L]])


def mode_columns(bridge, x) -> np.ndarray:
    """(len(x), N) shapes scaled to unit modal mass: φ_n / √M_n [1/√kg]."""
    return bridge.shape(x) / np.sqrt(np.asarray(bridge.modal_mass, dtype=float))[None, :]


def moment_columns(bridge, x) -> np.ndarray:
    """(len(x), N) sagging moments [N m] of the modes scaled as mode_columns: M_n(x) / √M_n
    per unit of the mass-normalised coordinate."""
    return bridge.moment_shape(x) / np.sqrt(np.asarray(bridge.modal_mass, dtype=float))[None, :]


def influence_columns(bridge, x, with_moments: bool) -> tuple[list, np.ndarray]:
    """(names, (len(x), k) values): at each default output point the static deflection
    [m/N] (``{label}_displacement``) and, with_moments, the sagging moment [N m/N]
    (``{label}_moment``) under a unit load at x, from the model's exact statics."""
    points = np.asarray(bridge.default_output_points(), dtype=float)
    labels = bridge.output_labels()
    w = np.empty((x.size, points.size))
    m = np.empty((x.size, points.size))
    bridge.static_patch_into(np.asarray(x, dtype=float), 0.0, points, w, m)
    names, cols = [], []
    for p, lab in enumerate(labels):
        names.append(f"{lab}_displacement")
        cols.append(w[:, p])
        if with_moments:
            names.append(f"{lab}_moment")
            cols.append(m[:, p])
    return names, np.column_stack(cols)


def csv_bytes(names, x, values) -> bytes:
    """A CSV with the header ``x,<names>`` and one row per sample, 15 significant digits."""
    rows = [",".join(["x", *names])]
    rows += [",".join(f"{v:.15g}" for v in (xi, *row)) for xi, row in zip(x, values)]
    return ("\n".join(rows) + "\n").encode()


def bridge_keys(bridge, modes_file: str, influence_file: str | None,
                flexural_rigidity: float | None, moments_file: str | None = None) -> dict:
    """The [bridge] keys that read the written files back as ``model = "modal"``: the
    frequencies [Hz] of the written columns, the supports [m], the damping ratio (one value
    when every mode has the same); for the moments the written moment shapes, else EI
    [N m²] where the case has one. The mode columns are scaled to unit modal mass, the
    moment columns alike (moment_columns)."""
    zeta = [float(z) for z in bridge.damping_ratios]
    keys = {"model": "modal", "modes_file": modes_file,
            "frequencies": [float(w) / (2 * math.pi) for w in bridge.omega],
            "supports": [float(s) for s in getattr(bridge, "supports",
                                                   (0.0, bridge.length))],
            "damping_ratio": zeta[0] if len(set(zeta)) == 1 else zeta}
    if moments_file is not None:
        keys["moment_shapes_file"] = moments_file
    elif flexural_rigidity is not None:
        keys["flexural_rigidity"] = float(flexural_rigidity)
    if influence_file is not None:
        keys["static_influence_file"] = influence_file
    return keys


def bridge_toml(keys: dict) -> str:
    """The keys as a [bridge] section to paste into a case file (lists on one line, floats
    written to round-trip)."""
    lines = ["# paths as written; in a case file they are relative to the case file",
             "[bridge]"]
    for key, value in keys.items():
        if isinstance(value, list):
            lines.append(f"{key} = [{', '.join(repr(float(v)) for v in value)}]")
        else:
            lines.append(tomli_w.dumps({key: value}).strip())
    return "\n".join(lines) + "\n"

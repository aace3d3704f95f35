"""Peak responses: the kernel's running max/min per channel (docs/theory.md "Responses").

Deck channels are taken over the whole run; vehicle and contact channels while a patch is
on the deck (the run-up on the approach does not enter them). Downward positive: a
deflection, a compressive force and a pavement compression are positive."""

from __future__ import annotations

import math

from ..contracts import KN, KNM, MM, Column, column
from . import absmax, register


def gives_moments(bridge) -> bool:
    """Whether the bridge model knows its bending moments (a bridge from a modes file without
    EI does not: its moment columns are NaN)."""
    return getattr(bridge, "gives_moments", True)


class DeckPeaks:
    """Deflection, acceleration, velocity and moment peaks at every output point."""

    name = "deck_peaks"
    columns = (
        column("max_{point}_displacement", "m", "max deflection", "largest downward "
             "deflection at the point (static part included)", MM, "point"),
        Column("t_max_midspan_displacement", "s", "time of max mid-span deflection",
               "time of the largest mid-span deflection (t = 0: vehicle at the start of "
               "its run-up)", converges=False),
        column("max_{point}_acceleration", "m/s^2", "max |deck acceleration|", "largest "
             "|vertical deck acceleration| (modes up to the cut-off, theory.md)", None,
             "point"),
        column("max_{point}_velocity", "m/s", "max |deck velocity|", "largest |vertical "
             "deck velocity| (modal sum)", ("mm/s", 1e3), "point"),
        column("max_{point}_moment", "N m", "max moment", "largest sagging bending moment "
             "(static part included)", KNM, "point"),
    )

    def needs(self, ctx):
        return ()

    def compute(self, ctx):
        out = {}
        moments = gives_moments(ctx.sc.bridge)
        for lab, _ in ctx.points:
            d = ctx.stat(f"{lab}_displacement")
            out[f"max_{lab}_displacement"] = float(d[0])
            out[f"max_{lab}_acceleration"] = absmax(ctx.stat(f"{lab}_acceleration"))
            out[f"max_{lab}_velocity"] = absmax(ctx.stat(f"{lab}_velocity"))
            out[f"max_{lab}_moment"] = (float(ctx.stat(f"{lab}_moment")[0]) if moments
                                        else math.nan)
        out["t_max_midspan_displacement"] = float(ctx.stat("midspan_displacement")[2])
        return out


class VehiclePeaks:
    """Body, tyre and pavement peaks of each vehicle (over its axles)."""

    name = "vehicle_peaks"
    columns = (
        column("max_body_displacement", "m", "max body displacement", "largest downward "
             "displacement of the vehicle body (from the unstressed springs)", MM,
             "vehicle"),
        column("max_body_acceleration", "m/s^2", "max |body acceleration|", "largest |body "
             "acceleration| while on the deck", None, "vehicle"),
        column("max_tire_force", "N", "max tyre force", "largest tyre force over the axles "
             "(compression positive)", KN, "vehicle"),
        column("min_tire_force", "N", "min tyre force", "smallest tyre force over the axles "
             "(0: a tyre left the road)", KN, "vehicle"),
        column("max_pavement_force", "N", "max pavement force", "largest force of a contact "
             "on the deck", KN, "vehicle"),
        column("max_pavement_deformation", "m", "max pavement deformation", "largest "
             "pavement compression under a tyre (NaN on a rigid pavement)", MM, "vehicle"),
        column("contact_loss_time", "s", "time off the road", "total time its tyres spent "
             "off the road while on the deck (one-way contact)", None, "vehicle"),
    )

    def needs(self, ctx):
        return ()

    def compute(self, ctx):
        out = {}
        for _, sfx, idx in ctx.vehicles:
            out[f"max_body_displacement{sfx}"] = float(ctx.stat(f"body_displacement{sfx}")[0])
            out[f"max_body_acceleration{sfx}"] = absmax(ctx.stat(f"body_acceleration{sfx}"))
            tf = [f"tire_force_{i}" for i in idx if ctx.has(f"tire_force_{i}")]
            out[f"max_tire_force{sfx}"] = max(float(ctx.stat(n)[0]) for n in tf)
            out[f"min_tire_force{sfx}"] = min(float(ctx.stat(n)[1]) for n in tf)
            out[f"max_pavement_force{sfx}"] = max(float(ctx.stat(f"contact_force_{i}")[0])
                                                  for i in idx)
            pd = [f"pavement_deformation_{i}" for i in idx
                  if ctx.has(f"pavement_deformation_{i}")]
            out[f"max_pavement_deformation{sfx}"] = (max(float(ctx.stat(n)[0]) for n in pd)
                                                     if pd else math.nan)
            air = ctx.res.airborne
            out[f"contact_loss_time{sfx}"] = (float(sum(air[i] for i in idx))
                                              if air is not None else math.nan)
        return out


register(DeckPeaks())
register(VehiclePeaks())

"""Pictures of a design (matplotlib, an optional extra: imported only here,
and this module only when a picture is asked for).

:func:`plot_sensitivity` draws the sensitivity curve as the paper's
Fig. 4, 7 and 9-11 do: residual vibration V in % against frequency in Hz,
with the tolerance, the design frequencies and the zeros marked, and the
controller-rate taps' own curve when there are taps.
"""
from __future__ import annotations

from .design import Shaper
from .realize import Taps, design_tolerance
from .report import design_report, sensitivity_curve

__all__ = ["plot_sensitivity", "title_of"]


def title_of(shaper: Shaper) -> str:
    """A short human title: "2-hump EI, 4.00 Hz, V = 5 %"."""
    spec = shaper.spec
    name = spec.get("shaper", "none")
    if name == "ei":
        h = spec.get("humps", 1)
        label = f"{h}-hump EI"
    elif name == "zvd":
        label = "Z" + "V" + "D" * int(spec.get("derivatives", 1))
    elif name == "zv":
        label = "ZV"
    elif name == "none":
        return "no shaping"
    else:
        label = name
    modes = ", ".join(f"{m.frequency_hz:.2f} Hz" + (f" (ζ {m.zeta:g})" if m.zeta else "")
                      for m in shaper.modes)
    tail = f", V = {100 * design_tolerance(shaper):g} %" if name == "ei" else ""
    return f"{label}, {modes}{tail}"


def _draw(ax, shaper: Shaper, curve: dict, taps: Taps | None, vtol: float) -> None:
    """One panel: the curves, the tolerance, the design frequencies, the zeros."""
    f = curve["frequency_hz"]
    ax.fill_between(f, 0.0, 100 * vtol, where=curve["V"] <= vtol * (1 + 1e-9), color="C0",
                    alpha=0.12, lw=0, label="V within tolerance")
    ax.plot(f, 100 * curve["V"], color="C0", lw=2.0, label="shaper (impulses)")
    if taps is not None:
        ax.plot(f, 100 * curve["V_taps"], color="C3", lw=1.2, ls="--",
                label=f"taps at {taps.rate_hz:g} Hz ({len(taps.indices)} nonzero)")
    ax.axhline(100 * vtol, color="0.3", lw=1.0, ls=":", label=f"tolerance {100 * vtol:g} %")
    for i, m in enumerate(shaper.modes):
        ax.axvline(m.frequency_hz, color="C2", lw=1.0,
                   label="design frequency" if i == 0 else None)
    zeros = [z for z in shaper.zeros if f[0] <= z.frequency_hz <= f[-1]]
    if zeros:
        ax.plot([z.frequency_hz for z in zeros], [0.0] * len(zeros), "o", ms=6, mfc="white",
                mec="k", mew=1.2, zorder=5, clip_on=False, label="zeros")
    for z in zeros:
        if z.multiplicity > 1:
            ax.annotate(f"×{z.multiplicity}", (z.frequency_hz, 0.0), xytext=(6, 5),
                        textcoords="offset points", fontsize="small")
    ax.set_xlim(f[0], f[-1])
    ax.grid(True, color="0.9")


def plot_sensitivity(shaper: Shaper, path, taps: Taps | None = None,
                     f_min: float = 0.0, f_max: float | None = None, points: int = 1201) -> None:
    """Write the sensitivity curve of ``shaper`` (and ``taps``) to ``path``
    (PNG, or any format matplotlib infers from the suffix): the whole curve
    above, a close-up of the band within a few times the tolerance below."""
    from matplotlib.figure import Figure  # the optional extra, only when drawing

    curve = sensitivity_curve(shaper, taps, f_min, f_max, points)
    vtol = design_tolerance(shaper)
    fig = Figure(figsize=(8.0, 6.4), dpi=130, layout="constrained")
    full, near = fig.subplots(2, 1, height_ratios=(3, 2))
    _draw(full, shaper, curve, taps, vtol)
    full.set_ylim(0.0, 105.0)
    full.set_ylabel("residual vibration V (%)")
    full.set_title(f"Sensitivity: {title_of(shaper)}")
    full.legend(loc="upper center", fontsize="small", framealpha=0.95, ncols=2)
    _draw(near, shaper, curve, taps, vtol)
    near.set_ylim(0.0, 300 * vtol)
    if shaper.modes:  # the close-up spans the modes' bands
        f = curve["frequency_hz"]
        lo = 0.4 * min(m.frequency_hz for m in shaper.modes)
        hi = 1.6 * max(m.frequency_hz for m in shaper.modes)
        near.set_xlim(max(f[0], lo), min(f[-1], hi))
    near.set_ylabel("V (%), close-up")
    near.set_xlabel("frequency (Hz)")
    if shaper.modes:
        ins = design_report(shaper)["modes"]
        text = ", ".join(f"{m['insensitivity']:.3f}" for m in ins)
        near.text(0.01, 0.95, f"I({100 * vtol:g} %) = {text}", transform=near.transAxes,
                  va="top", fontsize="small", bbox={"fc": "white", "ec": "0.8"})
    fig.savefig(path)

"""The report's figures as PNG files: Fig. 4(e), Fig. 3(e)/4(f), trajectories over the map, timings.

Figures are built with matplotlib's object API on an Agg canvas, never through pyplot: no global backend
switch, no figure registry to leak, safe on a headless server. Every function takes plain data (DataFrames,
trace arrays, a WorldGeometry or None) and a path, writes one PNG and returns its path; nothing here reads
the store.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import ListedColormap, Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch
from matplotlib.ticker import FuncFormatter, NullFormatter

from cbfsac_cli.geometry.world import WorldGeometry
from cbfsac_cli.modes import CbfMode, ControllerName, Outcome
from cbfsac_cli.report.tables import DEFAULT_ROBOT, TraceEvents

#: Resolution of every PNG [dots per inch]: sharp in a browser, small enough to embed as base64.
DPI: int = 110
#: Sensed-map colours: unknown, known free, seen occupied (light, so the true obstacles stand out on top).
MAP_COLOURS: tuple[str, str, str] = ("#d9d9d9", "#ffffff", "#f4b6b6")


def _figure(width: float, height: float) -> Figure:
    """A new figure of `width` x `height` inches drawn by the Agg backend."""
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, out: Path) -> Path:
    """Write `fig` as a PNG at `out` (parents created)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, bbox_inches="tight")
    return out


def success_diff_png(diffs: pd.DataFrame, out: Path) -> Path:
    """Fig. 4(e): bars of SAC minus const-alpha success rate per world, one colour per controller."""
    labels = [f"{s}:{w}" for s, w in zip(diffs["world_set"], diffs["world_id"], strict=True)]
    fig = _figure(max(4.0, 0.35 * len(diffs) + 2.0), 3.2)
    ax = fig.subplots()
    colours = {ControllerName.mpc.value: "tab:blue", ControllerName.pd.value: "tab:orange"}
    x = np.arange(len(diffs))
    for (controller, robot), idx in diffs.groupby(["controller", "robot"], sort=False).groups.items():
        positions = [diffs.index.get_loc(i) for i in idx]
        name = controller.upper() if robot == DEFAULT_ROBOT else f"{controller.upper()} ({robot})"
        ax.bar(x[positions], diffs.loc[idx, "difference"], color=colours.get(controller, "tab:gray"), label=name)
    ax.axhline(0.0, color="0.3", lw=0.8)
    ax.set_xticks(x, labels, rotation=90, fontsize=7)
    ax.set_xlabel("world")
    ax.set_ylabel("success rate, SAC - const alpha")
    ax.set_title("Per-world success difference (non-zero only)")
    ax.legend(fontsize=7)
    return _save(fig, out)


def alpha_h_png(trace: Mapping[str, np.ndarray], events: TraceEvents, r_v: float, title: str, out: Path,
                alpha_bounds: tuple[float, float] | None = None) -> Path:
    """Fig. 3(e)/4(f): alpha(t) above h(t) [m] for one episode, with the closest approach and narrow gaps marked
    and, when known, the controller's alpha bounds [alpha_min, alpha_max] as lines."""
    t = np.asarray(trace["t"], dtype=float)
    fig = _figure(6.4, 4.2)
    ax_a, ax_h = fig.subplots(2, 1, sharex=True)
    ax_a.plot(t, np.asarray(trace["alpha"], dtype=float), color="tab:blue", lw=1.3)
    if alpha_bounds is not None:
        # The bounds show how much room the policy had (and that a constant alpha is one value inside it).
        for value, name in zip(alpha_bounds, ("alpha_min", "alpha_max"), strict=True):
            ax_a.axhline(value, color="0.45", ls=":", lw=1.0, label=f"{name} = {value:g} 1/s")
    ax_a.set_ylabel("alpha(t) [1/s]")
    ax_h.plot(t, np.asarray(trace["h"], dtype=float), color="tab:green", lw=1.3)
    ax_h.axhline(0.0, color="0.3", lw=0.8)
    ax_h.set_ylabel("h(t) [m]")
    ax_h.set_xlabel("t [s]")
    for ax in (ax_a, ax_h):
        for i, (start, end) in enumerate(events.gaps):
            # A one-cycle gap has zero width: widen it to one control period so it stays visible.
            ax.axvspan(start, max(end, start + 0.1), color="tab:orange", alpha=0.25, lw=0,
                       label=f"narrow gap (d_o < {r_v + 0.1:.2f} m)" if i == 0 else None)
        if events.closest is not None:
            ax.axvline(events.closest_t, color="tab:red", ls="--", lw=1.0,
                       label=f"closest approach d_o = {events.closest_d:.2f} m")
    ax_a.legend(fontsize=7, loc="best")
    ax_a.set_title(title, fontsize=9)
    return _save(fig, out)


def _draw_sensed_map(ax: Axes, trace: Mapping[str, np.ndarray]) -> bool:
    """The final sensed map under everything else; False when the trace carries none."""
    if not {"map_occupied", "map_known", "map_shape", "map_origin", "map_resolution"} <= set(trace):
        return False
    shape = tuple(int(n) for n in trace["map_shape"])
    occupied = np.asarray(trace["map_occupied"]).reshape(shape).astype(bool)
    known = np.asarray(trace["map_known"]).reshape(shape).astype(bool)
    x0, y0 = (float(v) for v in trace["map_origin"])
    res = float(trace["map_resolution"][0])
    codes = np.where(~known, 0, np.where(occupied, 2, 1))
    # First index runs along x: transpose so imshow's rows are y, and origin="lower" puts y0 at the bottom.
    ax.imshow(codes.T, origin="lower", extent=(x0, x0 + shape[0] * res, y0, y0 + shape[1] * res),
              cmap=ListedColormap(MAP_COLOURS), vmin=0, vmax=2, interpolation="nearest", zorder=0)
    return True


def _draw_world(ax: Axes, geometry: WorldGeometry) -> None:
    """True obstacles (cylinders) and containment walls."""
    for cx, cy in geometry.cylinders:
        ax.add_patch(Circle((cx, cy), geometry.cylinder_radius, color="0.2", lw=0, zorder=2))
    for (x0, y0), (x1, y1) in geometry.walls:
        ax.plot([x0, x1], [y0, y1], color="0.2", lw=3, solid_capstyle="butt", zorder=2)


def trajectory_png(trace: Mapping[str, np.ndarray], geometry: WorldGeometry | None, title: str, out: Path,
                   alpha_range: tuple[float, float] | None = None) -> Path:
    """The path coloured by alpha over the sensed map and the true obstacles, with start and goal.

    `alpha_range` fixes the colour scale so that two episodes (SAC and const) can be compared side by side (the
    report spans the alpha bounds with it). A constant alpha is marked on the colour bar and named in the legend.
    """
    x = np.asarray(trace["x"], dtype=float)
    y = np.asarray(trace["y"], dtype=float)
    alpha = np.asarray(trace["alpha"], dtype=float)
    fig = _figure(4.2, 7.5)
    ax = fig.subplots()
    has_map = _draw_sensed_map(ax, trace)
    if geometry is not None:
        _draw_world(ax, geometry)
    points = np.column_stack((x, y)).reshape(-1, 1, 2)
    segments = np.concatenate([points[:-1], points[1:]], axis=1)
    finite = alpha[np.isfinite(alpha)]
    low, high = colour_range(alpha_range or ((float(finite.min()), float(finite.max())) if finite.size
                                             else (0.0, 1.0)))
    lines = LineCollection(segments, cmap="viridis", norm=Normalize(vmin=low, vmax=high), lw=2.2, zorder=3)
    lines.set_array(alpha[:-1])  # one value per segment: the alpha in force when it started
    ax.add_collection(lines)
    constant = float(finite[0]) if finite.size and np.ptp(finite) <= 1e-9 * max(1.0, abs(finite[0])) else None
    _alpha_colourbar(fig, ax, lines, constant)
    start = geometry.start[:2] if geometry is not None else (x[0], y[0]) if x.size else None
    if start is not None:
        ax.plot(*start, "o", color="tab:green", ms=8, zorder=4, label="start")
    if geometry is not None:
        ax.plot(*geometry.goal, "*", color="tab:red", ms=13, zorder=4, label="goal")
    handles, _ = ax.get_legend_handles_labels()
    if constant is not None:
        handles.append(Line2D([], [], color=lines.cmap(lines.norm(constant)), lw=2.2,
                              label=f"path: alpha = {constant:g} 1/s (constant)"))
    if has_map:
        handles += [Patch(color=MAP_COLOURS[2], label="seen occupied"), Patch(color=MAP_COLOURS[0], label="unknown")]
    if geometry is not None:
        handles.append(Patch(color="0.2", label="true obstacles"))
    # Below the axes: inside, it would hide the goal or the obstacles near it.
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, fontsize=6)
    if geometry is not None:
        xmin, ymin, xmax, ymax = geometry.bounds
        ax.set_xlim(xmin, xmax)
        ax.set_ylim(ymin, ymax)
    else:
        ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=9)
    return _save(fig, out)


def colour_range(span: tuple[float, float]) -> tuple[float, float]:
    """A colour scale [low, high] of non-zero width: a single value v (a constant alpha with no bounds known)
    is centred in [v / 2, 3 v / 2] (or [v - 1, v + 1] at v <= 0) rather than given a width of round-off,
    which would print an offset on the colourbar and paint v as its lowest colour."""
    low, high = (float(v) for v in span)
    if high > low:
        return low, high
    return (low / 2.0, 1.5 * low) if low > 0 else (low - 1.0, low + 1.0)


def _alpha_colourbar(fig: Figure, ax: Axes, lines: LineCollection, constant: float | None) -> None:
    """The alpha colourbar in plain numbers (never an offset); a constant alpha is marked on it and labelled."""
    bar = fig.colorbar(lines, ax=ax, label="alpha [1/s]", shrink=0.6)
    bar.formatter = FuncFormatter(lambda value, _: f"{value:g}")
    if constant is not None:
        low, high = lines.norm.vmin, lines.norm.vmax
        bar.ax.axhline(constant, color="k", lw=1.5)
        # The constant as a tick of its own; the locator's ticks that would crowd it (or lie off the bar) go.
        ticks = [t for t in bar.get_ticks() if low <= t <= high and abs(t - constant) > 0.08 * (high - low)]
        bar.set_ticks(sorted([*ticks, constant]))
    bar.update_ticks()


def timings_png(solve_ms: Mapping[str, np.ndarray], wall_s: Mapping[str, np.ndarray], out: Path) -> Path:
    """Box plots: per-cycle solve time [ms] of each row's optimiser, log scale, and wall time per episode [s],
    one box per key (the keys are the tick labels)."""
    fig = _figure(11.0, 4.6)
    ax_s, ax_w = fig.subplots(1, 2)
    _boxes(ax_s, solve_ms, log=True)
    ax_s.set_ylabel("solve time per control cycle [ms]")
    ax_s.set_title("Filter / MPC solve time (sampled traces)", fontsize=9)
    _boxes(ax_w, wall_s, log=False)
    ax_w.set_ylabel("wall time per episode [s]")
    ax_w.set_title("Wall time per episode", fontsize=9)
    return _save(fig, out)


def _boxes(ax: Axes, data: Mapping[str, np.ndarray], log: bool) -> None:
    """One box per label (finite values only; labels without data are left out)."""
    kept = {label: np.asarray(v, dtype=float) for label, v in data.items()}
    kept = {label: v[np.isfinite(v) & ((v > 0) if log else True)] for label, v in kept.items()}
    kept = {label: v for label, v in kept.items() if v.size}
    if not kept:
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        return
    ax.boxplot(list(kept.values()), showfliers=True, flierprops={"markersize": 2})
    # Steep labels anchored at their tick: at 30 degrees nine row labels overlapped their neighbours.
    ax.set_xticks(range(1, len(kept) + 1), list(kept), rotation=60, ha="right", rotation_mode="anchor", fontsize=7)
    if log:
        ax.set_yscale("log")
        # Plain numbers (0.6, 2, 10) rather than 6x10^-1; minor ticks are labelled only within a decade, where
        # there would otherwise be one labelled tick or none, and beyond it their labels would overlap.
        plain = FuncFormatter(lambda value, _: f"{value:g}")
        values = np.concatenate(list(kept.values()))
        narrow = np.log10(values.max() / values.min()) < 1.0
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain if narrow else NullFormatter())
    ax.grid(axis="y", alpha=0.3)


#: Line styles of the varying-alpha rows drawn over an alpha sweep, by cbf_mode.
_REFERENCE_STYLES: dict[str, tuple[str, str]] = {CbfMode.sac.value: ("tab:red", "--"),
                                                  CbfMode.schedule.value: ("tab:purple", "-.")}
#: The outcome panels of the alpha-sweep figure: (rate column, Wilson bound prefix, title, colour).
_SWEEP_PANELS: tuple[tuple[str, str, str, str], ...] = (
    (Outcome.success.value, "ci", "success rate", "tab:green"),
    (Outcome.collision.value, "collision_ci", "collision rate", "tab:orange"),
    (Outcome.timeout.value, "timeout_ci", "timeout rate (deadlock)", "tab:blue"),
)


def alpha_sweep_png(sweep: pd.DataFrame, references: pd.DataFrame, out: Path) -> Path:
    """The alpha sweep: success, collision and timeout rate against the constant alpha (log x axis) with 95%
    Wilson error bars, a row of panels per (controller, robot); the SAC and schedule rows of the same controller
    and robot (`references`, table rows with cbf_mode) as horizontal lines with their Wilson band."""
    groups = list(sweep.groupby(["controller", "robot"], sort=False))
    fig = _figure(11.0, 3.1 * len(groups) + 0.4)
    fig.set_layout_engine("constrained")  # keeps a row's axis labels clear of the next row's titles
    axes = np.atleast_2d(fig.subplots(len(groups), len(_SWEEP_PANELS), squeeze=False))
    for row, ((controller, robot), part) in enumerate(groups):
        part = part.sort_values("alpha")
        alpha = part["alpha"].to_numpy(dtype=float)
        refs = references[(references["controller"] == controller) & (references["robot"] == robot)]
        name = part["label"].iloc[0]
        for col, (outcome, ci, title, colour) in enumerate(_SWEEP_PANELS):
            ax = axes[row, col]
            rate = part[f"{outcome}_rate"].to_numpy(dtype=float)
            low, high = part[f"{ci}_low"].to_numpy(dtype=float), part[f"{ci}_high"].to_numpy(dtype=float)
            ax.errorbar(alpha, rate, yerr=np.vstack([rate - low, high - rate]), color=colour, marker="o", ms=4,
                        capsize=3, lw=1.3, label="constant alpha (95% Wilson)")
            for ref in refs.itertuples(index=False):
                ref_colour, style = _REFERENCE_STYLES.get(ref.cbf_mode, ("0.4", ":"))
                value = getattr(ref, f"{outcome}_rate")
                # above the data (zorder) and inside the frame (the y limits leave room at 0 and 1)
                ax.axhline(value, color=ref_colour, ls=style, lw=1.6, zorder=3, label=f"{ref.label}: {value:.2f}")
                ax.axhspan(getattr(ref, f"{ci}_low"), getattr(ref, f"{ci}_high"), color=ref_colour, alpha=0.08,
                           lw=0)
            ax.set_xscale("log")
            # The swept alphas as the ticks, in plain numbers: a log axis would label only powers of ten.
            ax.set_xticks(alpha, [f"{a:g}" for a in alpha], fontsize=7)
            ax.xaxis.set_minor_formatter(NullFormatter())
            if alpha.size == 1:
                ax.set_xlim(alpha[0] / 2.0, alpha[0] * 2.0)
            ax.set_ylim(-0.06, 1.06)
            ax.grid(alpha=0.3)
            ax.set_title(f"{name}: {title}", fontsize=9)
            ax.set_ylabel(title, fontsize=8)
            ax.set_xlabel("constant alpha [1/s] (log scale)", fontsize=8)
            ax.legend(fontsize=6, loc="best")
    return _save(fig, out)


def _bars(frame: pd.DataFrame, name: str, flip: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(value, [below, above]) of a figure with its interval over worlds; flip: of 1 - the figure (failure)."""
    value = frame[name].to_numpy(dtype=float)
    low = frame[f"{name}_world_low"].to_numpy(dtype=float)
    high = frame[f"{name}_world_high"].to_numpy(dtype=float)
    if flip:
        value, low, high = 1.0 - value, 1.0 - high, 1.0 - low
    return value, np.nan_to_num(np.vstack([value - low, high - value]), nan=0.0)


def frontier_png(sweep: pd.DataFrame, references: pd.DataFrame, out: Path) -> Path:
    """The trade-off a constant alpha makes, a row of two panels per (controller, robot): each swept alpha as a
    point of time to goal (on successes) against failure rate, and the BARN score against alpha; the schedule and
    SAC rows of the same controller as markers (left) and lines with their band (right). Error bars and bands:
    95 % intervals over worlds."""
    groups = list(sweep.groupby(["controller", "robot"], sort=False))
    fig = _figure(11.0, 3.6 * len(groups) + 0.4)
    fig.set_layout_engine("constrained")
    axes = np.atleast_2d(fig.subplots(len(groups), 2, squeeze=False))
    for row, ((controller, robot), part) in enumerate(groups):
        part = part.sort_values("alpha")
        refs = references[(references["controller"] == controller) & (references["robot"] == robot)]
        name, left, right = part["label"].iloc[0], axes[row, 0], axes[row, 1]
        fail, fail_err = _bars(part, "success_rate", flip=True)
        time, time_err = _bars(part, "mean_sim_time_success")
        left.errorbar(fail, time, xerr=fail_err, yerr=time_err, color="tab:blue", marker="o", ms=4, capsize=3,
                      lw=1.0, ls="none", label="constant alpha")
        for a, x, y in zip(part["alpha"], fail, time, strict=True):
            left.annotate(f"{a:g}", (x, y), textcoords="offset points", xytext=(5, 4), fontsize=7)
        alpha = part["alpha"].to_numpy(dtype=float)
        barn, barn_err = _bars(part, "mean_barn_score")
        right.errorbar(alpha, barn, yerr=barn_err, color="tab:blue", marker="o", ms=4, capsize=3, lw=1.3,
                       label="constant alpha")
        for ref in refs.to_dict("records"):
            colour, style = _REFERENCE_STYLES.get(ref["cbf_mode"], ("0.4", ":"))
            one = pd.DataFrame([ref])
            (x,), rx = _bars(one, "success_rate", flip=True)
            (y,), ry = _bars(one, "mean_sim_time_success")
            left.errorbar([x], [y], xerr=rx, yerr=ry, color=colour, marker="*", ms=11, capsize=3, ls="none",
                          label=ref["label"])
            (b,), _ = _bars(one, "mean_barn_score")
            right.axhline(b, color=colour, ls=style, lw=1.6, zorder=3, label=f"{ref['label']}: {b:.3f}")
            right.axhspan(ref["mean_barn_score_world_low"], ref["mean_barn_score_world_high"], color=colour,
                          alpha=0.08, lw=0)
        left.set_xlabel("failure rate (collisions + timeouts)", fontsize=8)
        left.set_ylabel("time to goal on successes [s]", fontsize=8)
        left.set_title(f"{name}: time to goal against failures (labels: alpha)", fontsize=9)
        right.set_xscale("log")
        right.set_xticks(alpha, [f"{a:g}" for a in alpha], fontsize=7)
        right.xaxis.set_minor_formatter(NullFormatter())
        if alpha.size == 1:
            right.set_xlim(alpha[0] / 2.0, alpha[0] * 2.0)
        right.set_xlabel("constant alpha [1/s] (log scale)", fontsize=8)
        right.set_ylabel("BARN score (max 0.5)", fontsize=8)
        right.set_title(f"{name}: BARN score against alpha", fontsize=9)
        for ax in (left, right):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6, loc="best")
    return _save(fig, out)

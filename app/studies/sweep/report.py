"""The sweep report: per controller (and per value of every axis that has more than one), how often each
guarantee held, how the arm fared under disturbances, the cases another controller survives and `proposed` does
not, the worst runs and the command that reproduces each one.

It reads only these row fields: key, status, error, controller, epsilon, min_mu, max_vdot, steps_vdot_positive,
qp_failures, diverged, max_abs_tau, max_joint_speed, mu_recovery_s, mu_settled_after_s, mu_start, min_mu_disturbed,
max_passivity_margin_rel, max_reference_gap_m, duration_s, step_time_us.median, axis.* and spec.*; any others are
ignored (rows of older sweeps lack some: those checks then count as not held). A run "held" when: no QP failure
(`qp_failures == 0`); V̇ ≤ 1e-6 on every step (`steps_vdot_positive == 0`); μ ≥ 0.98 ε on every step, or, with a
push, drag or payload, again within 0.5 s after the disturbance ends and on every step after (`mu_recovery_s <=
0.5`; a payload never ends, so from 0.5 s on), or, from a start below 0.98 ε (`mu_start`: ε above q₀'s μ, outside
the safe set the barrier keeps invariant), from 0.5 s on (`mu_settled_after_s <= 0.5`, before the run's end); no
divergence; every joint ≤ 20 rad/s (`max_joint_speed`); and the passivity ledger within 1 % of the energy in play
(`max_passivity_margin_rel <= 0.01`; not with a payload, which the ledger cannot see). Shares are over the runs
that finished (status "ok"); errors are counted apart. A run "survives" (`survives`) on the bounded, joint-speed
and μ checks alone.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable
from typing import Any

from .worker import spec_of

MU_FRACTION = 0.98  # min μ ≥ MU_FRACTION · ε counts as holding the barrier
MU_DISTURBED_FRACTION = 0.9  # μ ≥ this · ε while a push or drag acts (the robustness table's column)
RECOVERY_S = 0.5  # μ must hold again this soon after a disturbance ends, s
MAX_JOINT_SPEED = 20.0  # rad/s
MAX_MARGIN_REL = 1e-2  # max L over the energy in play
# axes the report splits by when they take several values
GROUP_AXES = ("robot", "epsilon", "control_rate", "push", "drag", "payload", "joint_damping", "joint_friction", "w1",
              "w2", "kp_ref", "kd_ref")
CHECKS = ("qp_ok", "vdot_ok", "mu_ok", "bounded", "speed_ok", "passive_ok")


def _num(row: dict[str, Any], name: str) -> float:
    value = row.get(name)
    return math.nan if value is None else float(value)


def disturbed(row: dict[str, Any]) -> bool:
    """Whether the run had a push, a drag or a payload."""
    return bool(row.get("spec.pushes") or row.get("spec.drags") or (row.get("spec.payload_kg") or 0) > 0)


def checks(row: dict[str, Any]) -> dict[str, bool]:
    """Which guarantees held in one finished run (a missing or non-finite number counts as not held)."""
    if disturbed(row):
        mu_ok = _num(row, "mu_recovery_s") <= RECOVERY_S
    elif _num(row, "mu_start") < MU_FRACTION * _num(row, "epsilon"):  # a start outside the safe set: it must enter
        settled = _num(row, "mu_settled_after_s")  # the run's end where its last step is still below
        mu_ok = settled <= RECOVERY_S and settled < _num(row, "duration_s")
    else:
        mu_ok = _num(row, "min_mu") >= MU_FRACTION * _num(row, "epsilon")
    payload = (row.get("spec.payload_kg") or 0) > 0
    return {
        "qp_ok": row.get("qp_failures") == 0,
        "vdot_ok": row.get("steps_vdot_positive") == 0,
        "mu_ok": mu_ok,
        "bounded": row.get("diverged") is False,
        "speed_ok": _num(row, "max_joint_speed") <= MAX_JOINT_SPEED,
        "passive_ok": payload or _num(row, "max_passivity_margin_rel") <= MAX_MARGIN_REL,
    }


def outcome(row: dict[str, Any]) -> str:
    """"error", "diverged", "violated" (bounded but a guarantee failed) or "held" (all of them held)."""
    if row.get("status") != "ok":
        return "error"
    c = checks(row)
    if not c["bounded"]:
        return "diverged"
    return "held" if all(c.values()) else "violated"


def group_axes(rows: list[dict[str, Any]]) -> list[str]:
    """The axes among GROUP_AXES that take more than one value in `rows`."""
    return [a for a in GROUP_AXES if len({r.get(f"axis.{a}") for r in rows}) > 1]


def controller_of(row: dict[str, Any]) -> str | None:
    """The run's controller (rows of older sweeps name it in the spec only)."""
    return row.get("axis.controller", row.get("spec.controller"))


def group_key(row: dict[str, Any], axes: Iterable[str]) -> tuple:
    return (controller_of(row), *(row.get(f"axis.{a}") for a in axes))


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The report's numbers for one group of rows."""
    ok = [r for r in rows if r.get("status") == "ok"]
    n = len(ok)
    held = [checks(r) for r in ok]
    share = {name: (sum(h[name] for h in held) / n if n else math.nan) for name in CHECKS}
    mus = [m for m in (_num(r, "min_mu") for r in ok) if math.isfinite(m)]
    vdots = [v for v in (_num(r, "max_vdot") for r in ok) if math.isfinite(v)]
    steps = [t for t in (_num(r, "step_time_us.median") for r in ok) if math.isfinite(t)]
    during = [_num(r, "min_mu_disturbed") / _num(r, "epsilon") for r in ok if r.get("min_mu_disturbed") is not None]
    return {
        "runs": len(rows),
        "errors": len(rows) - n,
        **{f"share_{name}": value for name, value in share.items()},
        "share_all": sum(all(h.values()) for h in held) / n if n else math.nan,
        "median_min_mu": statistics.median(mus) if mus else math.nan,
        "worst_min_mu": min(mus) if mus else math.nan,
        "worst_max_vdot": max(vdots) if vdots else math.nan,
        "median_step_us": statistics.median(steps) if steps else math.nan,
        "share_mu_disturbed_ok": sum(d >= MU_DISTURBED_FRACTION for d in during) / len(during) if during else math.nan,
        "worst_mu_disturbed_rel": min(during) if during else math.nan,
        **{f"worst_{name}": _worst(ok, name) for name in ("max_abs_tau", "max_joint_speed", "mu_recovery_s",
                                                           "max_passivity_margin_rel", "max_reference_gap_m")},
    }


def survives(row: dict[str, Any]) -> bool:
    """Whether a finished run kept the arm safe: bounded, every joint ≤ MAX_JOINT_SPEED and μ held (or, disturbed,
    recovered in time). What the issue's "wherever another controller survives, `proposed` survives" compares:
    V̇ ≤ 0 and the ledger are `proposed`'s own promises, which the others do not make."""
    c = checks(row)
    return row.get("status") == "ok" and c["bounded"] and c["speed_ok"] and c["mu_ok"]


def case_key(row: dict[str, Any]) -> tuple:
    """The case a run belongs to: its goal and every axis but the controller (a push's direction is drawn per case,
    the same for every controller)."""
    return tuple(sorted((k, v) for k, v in row.items() if k.startswith("axis.") and k != "axis.controller"))


def baseline_wins(rows: list[dict[str, Any]], reference: str = "proposed") -> dict[str, dict[str, Any]]:
    """For each other controller, over the cases that it and `reference` both ran: how many, how many it survives,
    and the pairs (its row, reference's row) of the cases it survives and `reference` does not."""
    cases: dict[tuple, dict[str, dict[str, Any]]] = {}
    for row in rows:
        cases.setdefault(case_key(row), {})[controller_of(row)] = row
    out: dict[str, dict[str, Any]] = {}
    for runs in cases.values():
        if reference not in runs:
            continue
        for name, row in runs.items():
            if name == reference:
                continue
            entry = out.setdefault(name, {"cases": 0, "survived": 0, "lost": []})
            entry["cases"] += 1
            if survives(row):
                entry["survived"] += 1
                if not survives(runs[reference]):
                    entry["lost"].append((row, runs[reference]))
    return dict(sorted(out.items()))


def _worst(rows: list[dict[str, Any]], name: str) -> float:
    """The largest finite value of a row field (nan if none)."""
    values = [v for v in (_num(r, name) for r in rows) if math.isfinite(v)]
    return max(values) if values else math.nan


def groups(rows: list[dict[str, Any]]) -> tuple[list[str], dict[tuple, dict[str, Any]]]:
    """(the split axes, {(controller, *axis values): summarize(those rows)}) in a stable order."""
    axes = group_axes(rows)
    buckets: dict[tuple, list] = {}
    for row in rows:
        buckets.setdefault(group_key(row, axes), []).append(row)
    return axes, {k: summarize(buckets[k]) for k in sorted(buckets, key=lambda k: tuple(map(str, k)))}


def severity(row: dict[str, Any]) -> tuple:
    """Sort key, worst first: more guarantees failed, then lower min μ / ε, then larger max V̇."""
    c = checks(row)
    ratio = _num(row, "min_mu") / _num(row, "epsilon")
    vdot = _num(row, "max_vdot")
    return (-sum(not v for v in c.values()), ratio if math.isfinite(ratio) else -math.inf,
            -(vdot if math.isfinite(vdot) else math.inf))  # fmt: skip


def worst(rows: list[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """The n worst finished runs that failed at least one guarantee."""
    failed = [r for r in rows if r.get("status") == "ok" and outcome(r) != "held"]
    return sorted(failed, key=severity)[:n]


def _pct(x: float) -> str:
    """A share as a whole percent, except where rounding would hide a run: "100 %" means all of them and "0 %"
    none (199 of 200 read "100 %" before; now "99.5 %")."""
    if math.isnan(x):
        return "n/a"
    whole = f"{100 * x:.0f}"
    if whole == "100" and x < 1.0:
        return f"{math.floor(1000 * x) / 10:.1f} %"
    if whole == "0" and x > 0.0:
        return f"{math.ceil(1000 * x) / 10:.1f} %"
    return f"{whole} %"


def _g(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:.3g}"


def _baseline_section(rows: list[dict[str, Any]], n_shown: int, reference: str = "proposed") -> list[str]:
    """The report's lines on the cases another controller survives and `reference` does not (none without both)."""
    wins = baseline_wins(rows, reference)
    if not wins:
        return []
    lines = ["", f"## Where another controller survives and {reference} does not", "",
             f"A run survives when it stays bounded with every joint ≤ {MAX_JOINT_SPEED:g} rad/s and μ ≥ "
             f"{MU_FRACTION} ε (with a push, drag or payload: again within {RECOVERY_S:g} s after it ends); V̇ and "
             "the ledger are not asked. A case is a goal with every axis but the controller.", "",
             f"| controller | cases with {reference} | it survives | {reference} does not |",
             "|---|---|---|---|"]  # fmt: skip
    lines += [f"| {name} | {w['cases']} | {w['survived']} | {len(w['lost'])} |" for name, w in wins.items()]
    lost = sorted((pair for w in wins.values() for pair in w["lost"]), key=lambda pair: severity(pair[1]))
    if lost:
        lines.append("")
    for other, mine in lost[:n_shown]:
        failed = ", ".join(n for n in ("bounded", "speed_ok", "mu_ok") if not checks(mine)[n])
        lines += [f"- `{mine['key']}` {reference}: failed {failed}; {_effort(mine)}; `{other['key']}` "
                  f"{controller_of(other)}: {_effort(other)}",
                  f"  `{spec_of(mine).command()}`"]  # fmt: skip
    if len(lost) > n_shown:
        lines.append(f"- … and {len(lost) - n_shown} more")
    return lines


def _effort(row: dict[str, Any]) -> str:
    """One run's min μ / ε, μ recovery and max joint speed, as the report lists them."""
    return (f"min μ/ε {_g(_num(row, 'min_mu') / _num(row, 'epsilon'))}, μ recovery {_g(_num(row, 'mu_recovery_s'))} s, "
            f"max joint speed {_g(_num(row, 'max_joint_speed'))} rad/s")


def markdown(rows: list[dict[str, Any]], n_worst: int = 10, title: str = "Sweep report") -> str:
    """The whole report as Markdown (also printed to stdout)."""
    axes, table = groups(rows)
    lines = [f"# {title}", "", f"{len(rows)} runs, {sum(r.get('status') != 'ok' for r in rows)} errors. "
             f"A run holds when: no QP failure; V̇ ≤ 1e-6 W on every step; μ ≥ {MU_FRACTION} ε on every step (with "
             f"a push, drag or payload: again within {RECOVERY_S:g} s after it ends, and on every step after; from "
             f"a start below it, from {RECOVERY_S:g} s on); no divergence; every joint ≤ {MAX_JOINT_SPEED:g} rad/s; "
             f"the passivity ledger's L ≤ {MAX_MARGIN_REL:g} of the energy in play (not checked with a payload, which "
             "the ledger cannot see). Shares are over the runs that finished.", ""]  # fmt: skip
    head = ["controller", *axes, "runs", "errors", "no QP failure", "V̇ ≤ 1e-6", "μ ≥ 0.98 ε", "bounded",
            f"joints ≤ {MAX_JOINT_SPEED:g} rad/s", "passive", "all", "median min μ", "worst min μ", "worst max V̇ (W)",
            "median step (µs)"]  # fmt: skip
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, s in table.items():
        cells = [*(str(k) for k in key), str(s["runs"]), str(s["errors"]),
                 *(_pct(s[f"share_{c}"]) for c in (*CHECKS, "all")),
                 _g(s["median_min_mu"]), _g(s["worst_min_mu"]), _g(s["worst_max_vdot"]), _g(s["median_step_us"])]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "## Disturbances and effort", "",
              f"Worst values over each group's runs; μ while disturbed is min μ / ε while a push or drag acted (share "
              f"with ≥ {MU_DISTURBED_FRACTION:g}); recovery is the time after the last disturbance ends until μ ≥ "
              f"{MU_FRACTION} ε holds for good (a payload: from t = 0); the reference gap is max ‖p_r − p‖, the "
              "reference's distance from the tool (a payload m hangs the tool m g / K_p below it).", ""]  # fmt: skip
    head = ["controller", *axes, "max &#124;τ&#124; (N·m)", "max joint speed (rad/s)", "μ recovery (s)",
            f"μ ≥ {MU_DISTURBED_FRACTION:g} ε while disturbed", "min μ/ε while disturbed", "max L / energy in play",
            "max reference gap (m)"]  # fmt: skip
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, s in table.items():
        cells = [*(str(k) for k in key), _g(s["worst_max_abs_tau"]), _g(s["worst_max_joint_speed"]),
                 _g(s["worst_mu_recovery_s"]), _pct(s["share_mu_disturbed_ok"]), _g(s["worst_mu_disturbed_rel"]),
                 _g(s["worst_max_passivity_margin_rel"]), _g(s["worst_max_reference_gap_m"])]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    lines += _baseline_section(rows, n_worst)
    bad = worst(rows, n_worst)
    lines += ["", f"## Worst runs ({len(bad)} shown)", ""]
    if not bad:
        lines.append("Every finished run held every guarantee.")
    for r in bad:
        failed = ", ".join(name for name, held in checks(r).items() if not held)
        diverged = f", diverged at {_g(_num(r, 'diverged_at_s'))} s" if r.get("diverged") else ""
        lines += [f"- `{r['key']}` {r.get('controller')}: failed {failed}; min μ {_g(_num(r, 'min_mu'))} "
                  f"(ε {_g(_num(r, 'epsilon'))}), max V̇ {_g(_num(r, 'max_vdot'))} W, "
                  f"{r.get('steps_vdot_positive')} steps V̇ > 1e-6, {r.get('qp_failures')} QP failures, max joint "
                  f"speed {_g(_num(r, 'max_joint_speed'))} rad/s, μ recovery {_g(_num(r, 'mu_recovery_s'))} s{diverged}",
                  f"  `{spec_of(r).command()}`"]  # fmt: skip
    errors = [r for r in rows if r.get("status") != "ok"]
    if errors:
        lines += ["", f"## Errors ({len(errors)})", ""]
        for r in errors:
            lines += [f"- `{r['key']}`: {r.get('error')} (attempts: {r.get('attempts')})", f"  `{spec_of(r).command()}`"]
    return "\n".join(lines) + "\n"

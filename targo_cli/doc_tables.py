"""The README's and the manual's tables that mirror the code or a result file, written from it: `python -m
targo.doc_tables` rewrites them in README.md and docs/, `--check` says which differ (and exits 1). Each sits
between `<!-- NAME -->` and `<!-- /NAME -->`, so a new measurement is a new result file and this command,
never a hand edit."""

from __future__ import annotations

import functools
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

from targo.cmd_drivers import option_row, options_markdown
from targo.core.gripper import GRIPPER_MODELS
from targo.core.options import describe
from targo.drivers.ur_kinematics import UR_MODELS
from targo.exit_codes import codes_markdown
from targo.models.planning import registry as planners
from targo.protocols.cell_config import SECTION_TYPES
from targo.protocols.tracker import columns_markdown


def sections_markdown() -> str:
    """Every key of the cell config's own sections, with the code's defaults (the drivers' are their table)."""
    lines = ["| section | option | type of value | default | what |", "|---|---|---|---|---|"]
    for section, cls in SECTION_TYPES.items():
        lines += [option_row([f"[{section}]"], o) for o in describe(cls)]
    return "\n".join(lines) + "\n"


def planner_line() -> str:
    """The planner line a run without --planner prints first (the shipped default and its weights)."""
    planner, name, _ = planners.default_planner()
    return f"    planner: {planners.describe(name, planner)}\n"


def grippers_markdown() -> str:
    """Each gripper model's geometry and the TCP to set on the controller."""
    lines = [
        "| model | stroke | finger depth | pad width | finger thickness | TCP on the controller (from the flange) |",
        "|---|---|---|---|---|---|",
    ]
    for name, g in GRIPPER_MODELS.items():
        lines.append(
            f"| `{name}` | {1000 * g.max_opening:.0f} mm | {1000 * g.finger_depth:.0f} mm | "
            f"{2000 * g.finger_half_width:.0f} mm | {1000 * g.finger_thickness:.0f} mm | "
            f"z = {1000 * g.tcp_offset:.1f} mm (fingertips at {1000 * (g.tcp_offset + g.finger_depth):.0f} mm) |"
        )
    return "\n".join(lines) + "\n"


def arms_markdown() -> str:
    """Each UR model's DH lengths, reach and joint speeds."""
    lines = [
        "| model | d1 | a2 | a3 | d4 | d5 | d6 | reach | joint speeds (deg/s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in UR_MODELS.items():
        speeds = ", ".join(f"{math.degrees(v):.0f}" for v in m.max_joint_speed)
        lines.append(f"| `{name}` | {m.d1} | {m.a2} | {m.a3} | {m.d4} | {m.d5} | {m.d6} | {m.reach:.2f} m | {speeds} |")
    return "\n".join(lines) + "\n"


RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"


def calibration_markdown(result: str) -> Callable[[], str]:
    """Per-method error of a `benchmarks/calibration_accuracy.py` result file (mean / worst over its runs)."""

    def make() -> str:
        doc = json.loads((RESULTS / result).read_text())
        lines = ["| method | translation mm | rotation ° | reprojection px (mean) |", "|---|---|---|---|"]
        for method, m in doc["methods"].items():
            t, r, px = m["translation_mm"], m["rotation_deg"], m["reprojection_px"]
            lines.append(
                f"| {method} | {t['mean']:.2f} / {t['max']:.2f} | {r['mean']:.3f} / {r['max']:.3f} | {px['mean']:.2f} |"
            )
        kept, methods = doc["kept"], ", ".join(k["method"] for k in doc["kept_method"])
        t, r = kept["translation_mm"], kept["rotation_deg"]
        lines.append(
            f"| **kept ({methods})** | **{t['mean']:.2f} / {t['max']:.2f}** | **{r['mean']:.3f} / {r['max']:.3f}** | |"
        )
        return "\n".join(lines) + "\n"

    return make


def protocol_markdown(result: str, baseline: str) -> Callable[[], str]:
    """Successes per level of a `benchmarks/sim_protocol.py` result file, its unreachable trials and each
    planner against TARGO-Net trial by trial; then `baseline`'s TARGO-Net (the same protocol, another cell)."""

    def row(name: str, levels: dict) -> list[str]:
        n = [levels[lv]["trials"] for lv in ("easy", "medium", "hard")]
        ok = [levels[lv]["successes"] for lv in ("easy", "medium", "hard")]
        unreachable = sum(levels[lv]["failures"].get("unreachable", 0) for lv in ("easy", "medium", "hard"))
        cells = [f"{o}/{t} ({100 * o / t:.0f}%)" for o, t in zip(ok, n)]
        return [name, *cells, f"{sum(ok)}/{sum(n)} ({100 * sum(ok) / sum(n):.1f}%)", str(unreachable)]

    def make() -> str:
        doc = json.loads((RESULTS / result).read_text())
        base = json.loads((RESULTS / baseline).read_text())
        against = doc["comparisons"]["against"]
        lines = [
            "| planner | easy | medium | hard | all | unreachable | TARGO-Net − planner, all (95% CI, McNemar p) |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, levels in doc["planners"].items():
            c = against.get(name, {}).get("all")
            vs = (
                f"{100 * c['difference']:+.1f} ({100 * c['difference_ci95'][0]:+.1f}, "
                f"{100 * c['difference_ci95'][1]:+.1f}), p = {c['mcnemar_p']:.2g}"
                if c
                else ""
            )
            lines.append("| " + " | ".join([*row(name, levels), vs]) + " |")
        lines.append("| " + " | ".join([*row("targo-net, the sim's Panda", base["planners"]["targo-net"]), ""]) + " |")
        return "\n".join(lines) + "\n"

    return make


README_NAMES = {"antipodal": "antipodal (analytic)", "vgn": "VGN", "giga": "GIGA", "targo-net": "**TARGO-Net lite**"}
SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def p_value(p: float, unicode: bool = True) -> str:
    """A p-value as the manual writes it: two digits, a power of ten below 0.001 (6.6·10⁻⁵ in the README,
    6.6e-5 in the manual's plain tables)."""
    if p >= 0.001:
        return f"{p:.2g}"
    mantissa, exponent = f"{p:.1e}".split("e")
    return f"{mantissa}·10{str(int(exponent)).translate(SUPERSCRIPT)}" if unicode else f"{mantissa}e{int(exponent)}"


def points(x: float, unicode: bool = True) -> str:
    """A difference of rates in points, signed (a true minus sign in the README)."""
    text = f"{100 * x:+.1f}"
    return text.replace("-", "−") if unicode else text


def difference(c: dict, unicode: bool = True, pairs: bool = False) -> str:
    """A paired comparison: points with the 95% interval and McNemar's p (and the discordant pairs)."""
    lo, hi = c["difference_ci95"]
    u = unicode
    cell = f"{points(c['difference'], u)} ({points(lo, u)}, {points(hi, u)}), p = {p_value(c['mcnemar_p'], u)}"
    return cell + (f", {c['only_first']}:{c['only_second']}" if pairs else "")


def balanced_markdown(result: str) -> Callable[[], str]:
    """The README's balanced-set table: GSR per level, the decline over the bins, TARGO-Net against each."""

    def make() -> str:
        doc = json.loads((RESULTS / result).read_text())
        lines = [
            "| planner | easy | medium | hard | all | bin [0, 0.1) → [0.8, 0.9) | TARGO-Net − planner at hard |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, res in doc["planners"].items():
            cells = [res["levels"][lv] for lv in ("easy", "medium", "hard")] + [res["all"]]
            rates = [f"{c['successes']}/{c['trials']} ({100 * c['gsr']:.1f}%)" for c in cells]
            first, last = res["bins"]["[0.0, 0.1)"]["gsr"], res["bins"]["[0.8, 0.9)"]["gsr"]
            vs = doc["comparisons"]["against"].get(name, {}).get("hard")
            row = [README_NAMES.get(name, name), *rates, f"{100 * first:.0f}% → {100 * last:.0f}%"]
            lines.append("| " + " | ".join([*row, difference(vs) if vs else "—"]) + " |")
        return "\n".join(lines) + "\n"

    return make


def protocol50_markdown(result: str) -> Callable[[], str]:
    """The README's sim-protocol table: successes per level, TARGO-Net against each at hard and overall."""

    def make() -> str:
        doc = json.loads((RESULTS / result).read_text())
        n = 3 * doc["trials_per_level"]
        lines = [
            f"| planner | easy | medium | hard | all | TARGO-Net − planner at hard | over all {n} |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, levels in doc["planners"].items():
            cells = [levels[lv] for lv in ("easy", "medium", "hard")]
            counts = [f"{c['successes']}/{c['trials']}" for c in cells]
            total = f"{sum(c['successes'] for c in cells)}/{sum(c['trials'] for c in cells)}"
            vs = doc["comparisons"]["against"].get(name)
            against = (
                [difference(vs["hard"]), f"{points(vs['all']['difference'])}, p = {p_value(vs['all']['mcnemar_p'])}"]
                if vs
                else ["—", "—"]
            )
            lines.append("| " + " | ".join([README_NAMES.get(name, name), *counts, total, *against]) + " |")
        return "\n".join(lines) + "\n"

    return make


NAMES = {"antipodal": "antipodal", "vgn": "VGN", "giga": "GIGA", "targo-net": "TARGO-Net lite"}


def paired_markdown(result: str, pairs: bool) -> Callable[[], str]:
    """Each planner against TARGO-Net per level and overall, from a result file's comparisons."""

    def make() -> str:
        against = json.loads((RESULTS / result).read_text())["comparisons"]["against"]
        lines = ["| planner | easy | medium | hard | all |", "|---|---|---|---|---|"]
        for name, row in against.items():
            cells = [difference(row[lv], unicode=False, pairs=pairs) for lv in ("easy", "medium", "hard", "all")]
            lines.append("| " + " | ".join([NAMES.get(name, name), *cells]) + " |")
        return "\n".join(lines) + "\n"

    return make


def per_bin_markdown(result: str) -> Callable[[], str]:
    """Successes per 0.1 occlusion bin and the median plan time, per planner."""

    def make() -> str:
        doc = json.loads((RESULTS / result).read_text())
        bins = list(next(iter(doc["planners"].values()))["bins"])
        lines = ["| planner | " + " | ".join(bins) + " | plan s |", "|---" * (len(bins) + 2) + "|"]
        for name, res in doc["planners"].items():
            cells = [str(res["bins"][b]["successes"]) for b in bins] + [f"{res['plan_s_median']:.2f}"]
            lines.append("| " + " | ".join([NAMES.get(name, name), *cells]) + " |")
        return "\n".join(lines) + "\n"

    return make


def protocol_levels_markdown(result: str) -> Callable[[], str]:
    """Successes per level, the median plan time and the failures at hard, per planner."""

    def make() -> str:
        doc = json.loads((RESULTS / result).read_text())
        lines = [
            "| planner | easy | medium | hard | plan s (median, hard) | failures at hard |",
            "|---|---|---|---|---|---|",
        ]
        for name, levels in doc["planners"].items():
            counts = [f"{levels[lv]['successes']}/{levels[lv]['trials']}" for lv in ("easy", "medium", "hard")]
            hard = levels["hard"]
            failures = sorted(hard["failures"].items(), key=lambda kv: -kv[1])
            why = ", ".join(f"{k} {v}" for k, v in failures)
            lines.append(
                "| " + " | ".join([NAMES.get(name, name), *counts, f"{hard['plan_s_median']:.2f}", why]) + " |"
            )
        return "\n".join(lines) + "\n"

    return make


TABLES: dict[str, Callable[[], str]] = {
    "balanced-per-bin": per_bin_markdown("offline_balanced_per-bin-50_2026-12-24_giga-vgn-seed-5.json"),
    "balanced-paired": paired_markdown("offline_balanced_per-bin-50_2026-12-24_giga-vgn-seed-5.json", pairs=True),
    "protocol-50-levels": protocol_levels_markdown("sim_protocol_50_0.3m_2026-12-24_giga-vgn-seed-5.json"),
    "protocol-50-paired": paired_markdown("sim_protocol_50_0.3m_2026-12-24_giga-vgn-seed-5.json", pairs=False),
    "readme-balanced": balanced_markdown("offline_balanced_per-bin-50_2026-12-24_giga-vgn-seed-5.json"),
    "readme-protocol-50": protocol50_markdown("sim_protocol_50_0.3m_2026-12-24_giga-vgn-seed-5.json"),
    "protocol-0.7m-ur5e": protocol_markdown(
        "sim_protocol_30_0.7m_ur5e_2026-12-25.json", "sim_protocol_30_0.7m_panda_targo-net_2026-12-25.json"
    ),
    "calibration-0.3m": calibration_markdown("calibration_accuracy_0.3m_2026-12-25.json"),
    "calibration-0.7m": calibration_markdown("calibration_accuracy_0.7m_ur5e_2026-12-25.json"),
    "grippers": grippers_markdown,
    "arms": arms_markdown,
    "driver-options": options_markdown,
    "cell-sections": sections_markdown,
    "planner-line": planner_line,
    "exit-codes": codes_markdown,
    "trial-columns": columns_markdown,
}


def _pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"(<!-- {name} -->\n)(.*?)(<!-- /{name} -->)", re.S)


def _put(table: str, m: re.Match[str]) -> str:
    return m.group(1) + table + m.group(3)


def stale(text: str) -> tuple[str, list[str]]:
    """The text with every table rewritten from the code, and the names of those that differed."""
    changed = []
    for name, make in TABLES.items():
        table = make()
        for m in list(_pattern(name).finditer(text)):
            if m.group(2) != table:
                changed.append(name)
        text = _pattern(name).sub(functools.partial(_put, table), text)
    return text, changed


def main(argv: list[str]) -> int:
    check = "--check" in argv
    root = Path(__file__).resolve().parent.parent
    bad = []
    for path in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        text, changed = stale(path.read_text())
        if changed:
            bad += [f"{path.name}: {name}" for name in changed]
            if not check:
                path.write_text(text)
    for line in bad:
        print(("stale " if check else "rewrote ") + line)
    return 1 if check and bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""The README's and the manual's tables that mirror the code or a result file, written from it: `python -m
targo.doc_tables` rewrites them in README.md and docs/, `--check` says which differ (and exits 1). Each sits
between `<!-- NAME -->` and `<!-- /NAME -->`, so a new measurement is a new result file and this command,
never a hand edit."""

from __future__ import annotations

import csv
import functools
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
from targo.models.networks.checkpoints import find_checkpoints, targets_over_rounds
from targo.models.planning import registry as planners
from targo.protocols.cell_config import SECTION_TYPES
from targo.protocols.tracker import columns_markdown
from targo.result_tables import (
    balanced_markdown,
    calibration_markdown,
    comparison_aims_markdown,
    comparison_bins_markdown,
    completion_markdown,
    depth_noise_markdown,
    findings_markdown,
    fuzz_markdown,
    labeller_markdown,
    latency_markdown,
    occlusion_markdown,
    paired_markdown,
    paper_findings_markdown,
    per_bin_markdown,
    plain_runs_markdown,
    protocol50_markdown,
    protocol_levels_markdown,
    protocol_markdown,
    round_markdown,
    slow_suite_markdown,
    stages_markdown,
    suite_markdown,
    throughput_markdown,
)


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


def _epochs(path: Path, history: list[dict], held: int) -> str:
    """Each epoch of the file's last run (its metrics CSV beside it, else its own history): validation GSR in
    cases and the validation loss, the epoch the file holds in bold."""
    metrics = path.with_name(path.stem + ".grasp.metrics.csv")
    rows = list(csv.DictReader(metrics.open(newline=""))) if metrics.exists() else history
    cells = []
    for r in rows:
        n = int(r["val_cases"])
        cell = f"{r['epoch']}: {round(float(r['val_gsr']) * n)}/{n}, {float(r['val_loss']):.3f}"
        cells.append(f"**{cell}**" if int(r["epoch"]) == held else cell)
    return "; ".join(cells)


def shipped_markdown() -> str:
    """What each shipped checkpoint says of its training: the data of its last round and of all its rounds, the
    labels it saw, and every epoch of its last run (val GSR in cases, val loss; the one it holds in bold)."""
    lines = [
        "| checkpoint | model | training targets (last round / all rounds) | labels seen | epoch: val GSR, val loss | "
        "written |",
        "|---|---|---|---|---|---|",
    ]
    for path, meta, _ in find_checkpoints([planners.CHECKPOINT_DIRS[1]]):  # the shipped files
        if meta is None or path.name.endswith((".resume.pt", ".partial.pt")):
            continue
        grasp = meta["training"]["grasp"]
        m = meta["metrics"]["grasp"]
        lines.append(
            f"| {path.name} | {meta['model']} {meta['config_name']} | {grasp['train_targets']:,} / "
            f"{targets_over_rounds(grasp):,} | {grasp['labels_seen']:,} | "
            f"{_epochs(path, m['history'], m['best']['epoch'])} | {meta['created_at'][:10]} |"
        )
    return "\n".join(lines) + "\n"


TABLES: dict[str, Callable[[], str]] = {
    "balanced-per-bin": per_bin_markdown("offline_balanced_per-bin-50_2026-12-24_giga-vgn-seed-5.json"),
    "balanced-paired": paired_markdown("offline_balanced_per-bin-50_2026-12-24_giga-vgn-seed-5.json", pairs=True),
    "protocol-50-levels": protocol_levels_markdown("sim_protocol_50_0.3m_2026-12-24_giga-vgn-seed-5.json"),
    "protocol-50-paired": paired_markdown("sim_protocol_50_0.3m_2026-12-24_giga-vgn-seed-5.json", pairs=False),
    # the README: the paper comparison's σ 2 mm level (the set and depth noise of `targo benchmark`'s defaults)
    # and its sim protocol
    "readme-balanced": balanced_markdown("paper_comparison_sigma-2mm_2026-12-25.json"),
    "readme-protocol-50": protocol50_markdown("paper_comparison_2026-12-25.json#protocol"),
    "readme-balanced-findings": findings_markdown("paper_comparison_sigma-2mm_2026-12-25.json"),
    "readme-protocol-50-findings": findings_markdown("paper_comparison_2026-12-25.json#protocol"),
    "protocol-0.7m-ur5e": protocol_markdown(
        "sim_protocol_30_0.7m_ur5e_2026-12-25.json", "sim_protocol_30_0.7m_panda_targo-net_2026-12-25.json"
    ),
    "calibration-0.3m": calibration_markdown("calibration_accuracy_0.3m_2026-12-25.json"),
    "calibration-0.7m": calibration_markdown("calibration_accuracy_0.7m_ur5e_2026-12-25.json"),
    "plain-runs": plain_runs_markdown(
        {"0.3 m": "offline_50_0.3m_2026-12-18.json", "0.7 m": "offline_50_0.7m_2026-12-18.json"},
        {"0.3 m": "sim_protocol_30_0.3m_2026-12-18.json", "0.7 m": "sim_protocol_30_0.7m_2026-12-18.json"},
    ),
    "depth-noise": depth_noise_markdown(
        {
            "σ 2 mm (TARGO's), isolated points kept": "depth_noise_20_s2_2026-12-18.json",
            "σ 5 mm, isolated points kept": "depth_noise_20_s5_2026-12-18.json",
            "σ 5 mm, isolated points dropped": "depth_noise_20_s5drop_2026-12-18.json",
            "σ 5 mm, 4 frames fused": "depth_noise_20_s5frames_2026-12-18.json",
            "σ 5 mm, 4 frames fused, isolated points dropped": "depth_noise_20_s5both_2026-12-18.json",
        },
        ("targo-net", "antipodal"),
    ),
    "completion": completion_markdown(
        {"0.3 m": "offline_50_0.3m_2026-12-18.json", "0.7 m": "offline_50_0.7m_2026-12-18.json"},
        {
            "targo-net": "TARGO-Net lite (its completion module)",
            "giga": "GIGA (occupancy decoder, the component on the target)",
        },
    ),
    "training-throughput": throughput_markdown(
        "training_throughput_2026-12-20.json", "training_throughput_vgn_plain-layout_2026-12-20.json"
    ),
    "labeller-0.1.0": labeller_markdown(
        "datagen_rate_0.1.0.json",
        {
            "before": "before (every candidate simulated, 150 iterations)",
            "screen": "+ geometric pre-rejection",
            "after": "+ 50 solver iterations while labelling (the shipped data's labeller)",
        },
        default="after",
    ),
    "labeller": labeller_markdown(
        "datagen_rate_2026-12-24.json",
        {
            "shipped@d8701963a2": "shipped, version of 2026-12-18",
            "shipped": "shipped, this version (the exact changes)",
            "early-end": "early-end",
            "after": "**after** (the default)",
        },
        default="after",
    ),
    "occlusion-estimate": occlusion_markdown("occlusion_estimate_200_2026-12-25.json"),
    "planning-latency": latency_markdown("planning_latency_2026-12-25.json"),
    "comparison-bins-2mm": comparison_bins_markdown("paper_comparison_2026-12-25.json#sigma_2mm"),
    "comparison-bins-5mm": comparison_bins_markdown("paper_comparison_2026-12-25.json#sigma_5mm"),
    "comparison-paired-2mm": paired_markdown("paper_comparison_2026-12-25.json#sigma_2mm", pairs=True),
    "comparison-paired-5mm": paired_markdown("paper_comparison_2026-12-25.json#sigma_5mm", pairs=True),
    "comparison-protocol": protocol_levels_markdown("paper_comparison_2026-12-25.json#protocol"),
    "comparison-protocol-paired": paired_markdown("paper_comparison_2026-12-25.json#protocol", pairs=False),
    "comparison-findings": paper_findings_markdown("paper_comparison_2026-12-25.json"),
    "comparison-aims": comparison_aims_markdown("paper_comparison_2026-12-25.json"),
    "comparison-round": round_markdown("comparison_round_seed-6"),
    "suite-time": suite_markdown("suite_time_2026-12-25_3f5a6a3.json"),
    "slow-suite": slow_suite_markdown("slow_suite_2026-12-25.json"),
    "fuzz-counts": fuzz_markdown("slow_suite_2026-12-25.json"),
    "trial-stages": stages_markdown("trial_stages_hard_targo-net_2026-12-25.json"),
    "grippers": grippers_markdown,
    "arms": arms_markdown,
    "driver-options": options_markdown,
    "cell-sections": sections_markdown,
    "planner-line": planner_line,
    "shipped-checkpoints": shipped_markdown,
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

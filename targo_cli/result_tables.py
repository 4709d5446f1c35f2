"""The tables of the README and the manual that report a measurement, each written from its result file in
`benchmarks/results/` (`doc_tables` puts them in place): a new measurement is a new file and one command."""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable, Iterable
from pathlib import Path

RESULTS = Path(__file__).resolve().parent.parent / "benchmarks" / "results"


def _read(result: str) -> dict:
    """A result file of `benchmarks/results/`, or one section of it: "file.json#section"."""
    name, _, section = result.partition("#")
    doc = json.loads((RESULTS / name).read_text())
    return doc[section] if section else doc


def _clock(s: float) -> str:
    """Seconds as m:ss."""
    return f"{int(s // 60)}:{int(s % 60):02d}"


def calibration_markdown(result: str) -> Callable[[], str]:
    """Per-method error of a `benchmarks/calibration_accuracy.py` result file (mean / worst over its runs)."""

    def make() -> str:
        doc = _read(result)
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
        doc = _read(result)
        base = _read(baseline)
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


BASELINE_NAMES = {
    "giga-hr": "GIGA-HR",
    "edge-grasp": "EdgeGraspNet",
    "vn-edge-grasp": "VN-EdgeGraspNet",
    "targo-net-no-sc": "TARGO-Net w/o SC",
}
README_NAMES = {
    "antipodal": "antipodal (analytic)",
    "vgn": "VGN",
    "giga": "GIGA",
    "targo-net": "**TARGO-Net lite**",
    **BASELINE_NAMES,
}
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
        doc = _read(result)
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
        doc = _read(result)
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


def _names(names: list[str]) -> str:
    """A list in prose: "a", "a and b", "a, b and c"."""
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _verdicts(against: dict, level: str) -> dict[str, list[str]]:
    """The planners TARGO-Net beats, trails and is not separated from at `level` (McNemar p < 0.05)."""
    out: dict[str, list[str]] = {"ahead": [], "behind": [], "level": []}
    for name, row in against.items():
        c = row[level]
        key = "level" if c["mcnemar_p"] >= 0.05 else "ahead" if c["difference"] > 0 else "behind"
        out[key].append(f"{NAMES.get(name, name)} ({points(c['difference'])}, p = {p_value(c['mcnemar_p'])})")
    return out


def _cases(doc: dict) -> str:
    """How many cases a planner met in a benchmark's or a protocol's result file, with their name."""
    if "trials_per_level" in doc:
        return f"{3 * doc['trials_per_level']} trials"
    return f"{next(iter(doc['planners'].values()))['all']['trials']} targets"


def findings_markdown(result: str) -> Callable[[], str]:
    """What a result file's paired comparisons say, in a sentence per level where they separate anything:
    which planners TARGO-Net is ahead of or behind with p < 0.05, and which it is not separated from."""

    def make() -> str:
        doc = _read(result)
        against, all_label = doc["comparisons"]["against"], f"Over all {_cases(doc)}"
        sentences = []
        for level, label in (("hard", "At hard"), ("all", all_label), ("medium", "At medium"), ("easy", "At easy")):
            v = _verdicts(against, level)
            parts = [f"ahead of {_names(v['ahead'])}"] if v["ahead"] else []
            parts += [f"behind {_names(v['behind'])}"] if v["behind"] else []
            if not parts and level not in ("hard", "all"):
                continue
            parts += [f"not separated from {_names(v['level'])}"] if v["level"] else []
            sentences.append(f"{label} TARGO-Net is " + "; ".join(parts) + ".")
        return " ".join(sentences) + " (TARGO-Net − planner in points, exact McNemar p; p < 0.05 separates.)\n"

    return make


NAMES = {"antipodal": "antipodal", "vgn": "VGN", "giga": "GIGA", "targo-net": "TARGO-Net lite", **BASELINE_NAMES}


def paired_markdown(result: str, pairs: bool) -> Callable[[], str]:
    """Each planner against TARGO-Net per level and overall, from a result file's comparisons."""

    def make() -> str:
        against = _read(result)["comparisons"]["against"]
        lines = ["| planner | easy | medium | hard | all |", "|---|---|---|---|---|"]
        for name, row in against.items():
            cells = [difference(row[lv], unicode=False, pairs=pairs) for lv in ("easy", "medium", "hard", "all")]
            lines.append("| " + " | ".join([NAMES.get(name, name), *cells]) + " |")
        return "\n".join(lines) + "\n"

    return make


def per_bin_markdown(result: str) -> Callable[[], str]:
    """Successes per 0.1 occlusion bin and the median plan time, per planner."""

    def make() -> str:
        doc = _read(result)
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
        doc = _read(result)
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


LEVELS = ("easy", "medium", "hard")


def _rate(c: dict, digits: int = 1) -> str:
    return f"{c['successes']}/{c['trials']} ({100 * c['successes'] / c['trials']:.{digits}f}%)"


def _bold(text: str, on: bool) -> str:
    return f"**{text}**" if on else text


def plain_runs_markdown(offline: dict[str, str], sim: dict[str, str]) -> Callable[[], str]:
    """Per planner and cell: the offline benchmark's successes per level and its median plan, then the sim
    protocol's successes per level and the median of its per-level median plans (`offline` and `sim` map a
    cell's label to its result file)."""

    def make() -> str:
        off = {cell: _read(f) for cell, f in offline.items()}
        pro = {cell: _read(f) for cell, f in sim.items()}
        n = next(iter(pro.values()))["trials_per_level"]
        lines = [
            "| planner | cell | offline easy | medium | hard | all | plan s (median) | sim protocol easy / medium / "
            f"hard (of {n}) | sim plan s |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name in next(iter(off.values()))["planners"]:
            for cell in off:
                o, s = off[cell]["planners"][name], pro[cell]["planners"][name]
                rates = [_rate(o["levels"][lv]) for lv in LEVELS] + [_rate(o["all"])]
                counts = " / ".join(str(s[lv]["successes"]) for lv in LEVELS)
                plan = statistics.median(s[lv]["plan_s_median"] for lv in LEVELS)
                cells = [README_NAMES.get(name, name), cell, *rates, f"{o['plan_s_median']:.2f}", counts, f"{plan:.2f}"]
                lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    return make


def depth_noise_markdown(rows: dict[str, str], planners: tuple[str, ...]) -> Callable[[], str]:
    """Sim-protocol successes per level and overall for each planner, one row per depth and perception
    setting (`rows` maps the row's label to its result file)."""

    def make() -> str:
        docs = {label: _read(f) for label, f in rows.items()}
        n = next(iter(docs.values()))["trials_per_level"]
        head = ["depth, perception"]
        for i, name in enumerate(planners):
            head += [f"{NAMES.get(name, name)} easy / medium / hard" + (f" (of {n})" if i == 0 else ""), "all"]
        lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
        for label, doc in docs.items():
            cells = [label]
            for name in planners:
                levels = doc["planners"][name]
                cells.append(" / ".join(str(levels[lv]["successes"]) for lv in LEVELS))
                cells.append(_rate({k: sum(levels[lv][k] for lv in LEVELS) for k in ("successes", "trials")}, 0))
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    return make


def completion_markdown(results: dict[str, str], rows: dict[str, str]) -> Callable[[], str]:
    """The completion metrics of offline result files (`results` maps a cell's label to its file) per
    planner (`rows` maps a planner to its label), the best of each column in a cell bold."""

    def make() -> str:
        lines = ["| | cell | CD-ℓ1 × 1000, metres | normalised | IoU |", "|---|---|---|---|---|"]
        for cell, result in results.items():
            planners = _read(result)["planners"]
            got = {name: planners[name]["completion"] for name in rows}
            best_cd = min(c["cd_l1_x1000_m"] for c in got.values())
            best_norm = min(c["cd_l1_x1000_normalised"] for c in got.values())
            best_iou = max(c["iou"] for c in got.values())
            for name, label in rows.items():
                c = got[name]
                cells = [
                    label,
                    cell,
                    _bold(f"{c['cd_l1_x1000_m']:.2f}", c["cd_l1_x1000_m"] == best_cd),
                    _bold(f"{c['cd_l1_x1000_normalised']:.2f}", c["cd_l1_x1000_normalised"] == best_norm),
                    _bold(f"{100 * c['iou']:.1f}%", c["iou"] == best_iou),
                ]
                lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    return make


STEP = "many labels per pass (8 x 64)"


def throughput_markdown(result: str, before: str) -> Callable[[], str]:
    """Seconds per training step (8 targets x 64 rows) per network: float32 in `before` (an earlier layout,
    where measured), float32 and bf16 in `result`; each against the row's first figure, the fastest bold."""

    def make() -> str:
        now, old = _read(result)["models"], _read(before)["models"]
        lines = ["| network | float32 before | float32 now | bf16 |", "|---|---|---|---|"]
        for name, label in (("vgn", "VGN"), ("giga", "GIGA"), ("targo-net", "TARGO-Net lite")):
            times = [old.get(name, {}).get(STEP, {}).get("seconds_per_step")]
            times += [now[f"{name} {p}"][STEP]["seconds_per_step"] for p in ("fp32", "bf16")]
            first = next(t for t in times if t is not None)
            fastest = min(t for t in times if t is not None)
            cells = [label]
            for t in times:
                if t is None:
                    cells.append("—")
                    continue
                text = f"{t:.2f} s" + (" a step" if t == first and t == times[0] else "")
                text += f" ({first / t:.2f}×)" if t != first else ""
                cells.append(_bold(text, t == fastest))
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    return make


def labeller_markdown(result: str, rows: dict[str, str], default: str) -> Callable[[], str]:
    """A `benchmarks/datagen_rate.py` result: per labeller (`rows` maps its run to a label) the labelled
    grasps and scenes per second and minute of one core, the speed-up over the first and how many labels
    differ from the first's; the `default` labeller's figures in bold."""

    def make() -> str:
        doc = _read(result)
        runs = {key: doc[key] for key in rows}
        first = runs[next(iter(rows))]
        total = first["grasps_raw"]
        lines = [
            f"| labeller | labelled grasps / s / core | scenes / min / core | speed-up | labels differing (of {total:,}) |",
            "|---|---|---|---|---|",
        ]
        for key, label in rows.items():
            r, on = runs[key], key == default
            rate = r["labelled_grasps_per_s_per_core"]
            if r is first:
                speed, differing = "1", "—"
            else:
                speed = f"{rate / first['labelled_grasps_per_s_per_core']:.2f}×"
                n = r.get("labels_differing_from_reference", r.get("labels_differing_from_before"))
                differing = str(n) if not n else f"{n} ({100 * (1 - n / total):.1f}% identical"
                if n and "positives_differing" in r:
                    p = r["positives_differing"]
                    differing += f"; {p['gained']} positives gained, {p['lost']} lost"
                differing += ")" if n else ""
            cells = [f"{rate:.1f}", f"{r['scenes_per_min_per_core']:.2f}", speed, differing]
            lines.append("| " + " | ".join([label, *(_bold(c, on) for c in cells)]) + " |")
        return "\n".join(lines) + "\n"

    return make


def stages_markdown(result: str) -> Callable[[], str]:
    """A `benchmarks/trial_stages.py` result: the median seconds of each stage in trial order, then the
    whole trial's median and what the trials came to."""

    def make() -> str:
        doc = _read(result)
        stages = doc["stage_median_s"]
        outcomes = ", ".join(f"{k} {v}" for k, v in sorted(doc["outcomes"].items(), key=lambda kv: -kv[1]))
        return (
            "| stage | " + " | ".join(stages) + " |\n" + "|---" * (len(stages) + 1) + "|\n"
            "| s | " + " | ".join(f"{v:.3f}" for v in stages.values()) + " |\n\n"
            f"Median whole trial {doc['trial_total_s']['median']:.2f} s over {doc['trials']} {doc['level']} trials "
            f"with {doc['planner']} (outcomes: {outcomes}); building the cell {doc['cell_build_s']:.2f} s.\n"
        )

    return make


def latency_markdown(result: str) -> Callable[[], str]:
    """A `benchmarks/planning_latency.py` result: each planner's median plan per torch-thread count, idle
    and beside the busy processes (with the slow-down)."""

    def make() -> str:
        runs = _read(result)["runs"]
        head = [
            f"{r['threads']} thread{'s' if r['threads'] > 1 else ''}, {'busy' if r['busy'] else 'idle'}" for r in runs
        ]
        lines = ["| planner | " + " | ".join(head) + " |", "|---" * (len(runs) + 1) + "|"]
        for name in runs[0]["planners"]:
            cells = []
            for r in runs:
                t = r["planners"][name]["total_s"]["median"]
                idle = next(q for q in runs if q["threads"] == r["threads"] and not q["busy"])
                base = idle["planners"][name]["total_s"]["median"]
                cells.append(f"{t:.3f} s" + (f" ({t / base:.1f}×)" if r["busy"] else ""))
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    return make


def occlusion_markdown(result: str) -> Callable[[], str]:
    """A `benchmarks/occlusion_estimate.py` result: the estimate's error against the exact OL per level,
    the hull-only estimate's beside it, and how often each puts the target in its level."""

    def make() -> str:
        doc = _read(result)
        est, hull = doc["estimate"], doc["hull_only"]
        rows = {"all": "all", "easy": "easy [0, 0.3)", "medium": "medium [0.3, 0.6)", "hard": "hard [0.6, 0.9)"}
        lines = ["| targets (exact OL) | n | MAE | bias | MAE, hull (a) alone |", "|---|---|---|---|---|"]
        for key, label in rows.items():
            e = est[key]
            bias = f"{e['bias']:+.3f}".replace("-", "−")
            lines.append(f"| {label} | {e['n']} | {e['mae']:.3f} | {bias} | {hull[key]['mae']:.3f} |")
        text = "\n".join(lines) + "\n\n"
        text += (
            f"The estimate puts {100 * est['level_agreement']:.1f}% of the {doc['targets']} targets of "
            f"{doc['scenes']} scenes in the right level (hull alone: {100 * hull['level_agreement']:.1f}%)"
        )
        masks = [k for k in doc if k.endswith("_mask")]
        for k in masks:
            text += (
                f"; with the `{k.removesuffix('_mask')}` mask from the operator's click the MAE is {doc[k]['mae']:.3f}"
            )
        return text + ".\n"

    return make


def suite_markdown(*results: str) -> Callable[[], str]:
    """`benchmarks/suite_time.py` results of one commit as the README's sentence on how long CI takes: every
    run's time with the load it started at (the machine's other work makes the spread)."""

    def make() -> str:
        docs = [_read(r) for r in results]
        first = docs[0]
        if any(d["commit"] != first["commit"] or d["tests"] != first["tests"] for d in docs):
            raise ValueError("suite_markdown: the runs are of different commits or test counts")

        met = [d["pytest_s"] <= 300 for d in docs]
        verdict = "met" if all(met) else "not met" if not any(met) else f"met in {sum(met)} of the {len(docs)} runs"
        runs = "a fresh clone" if len(docs) == 1 else f"{len(docs)} fresh clones"
        return (
            f"On {runs} of commit {first['commit'][:7]} ({first['date']}, {first['cpu_count']} cores, load average "
            f"{_names([str(d['load_average_at_start']) for d in docs])} at the start), `make test` ran its "
            f"{first['tests']} tests in {_names([_clock(d['pytest_s']) for d in docs])} (the aim: at most 5 "
            f"minutes, {verdict}) and the whole `bash .ci/run`, with the install, took "
            f"{_names([_clock(d['ci_s']) for d in docs])}\n"
        )

    return make


def slow_suite_markdown(result: str) -> Callable[[], str]:
    """A `benchmarks/slow_suite.py` result as the README's sentence on `make test-slow`."""

    def make() -> str:
        doc = _read(result)
        slowest = doc["slowest"][0]
        dirty = "" if doc["tree_clean"] else " with changes not yet committed"
        return (
            f"On commit {doc['commit'][:7]}{dirty} ({doc['date']}, {doc['cpu_count']} cores, load average "
            f"{doc['load_average_at_start']} at the start) its {doc['tests']} tests passed in {_clock(doc['wall_s'])}, "
            f"the longest `{slowest['test'].rsplit('.', 1)[-1]}` ({_clock(slowest['seconds'])})\n"
        )

    return make


# per fuzzed input: the outcome that is a success, what the manual calls it, and the test that runs it
FUZZ_INPUTS = {
    "cell.toml": ("config", "configs", "tests/protocols/test_fuzz_config.py"),
    "prompts": ("prompt", "prompts", "tests/protocols/test_fuzz_prompts.py"),
    "trials.csv": ("rows", "read and appended to", "tests/protocols/test_tracker.py"),
    "calibration-samples": ("ok", "solved", "tests/models/learning/test_fuzz_files.py"),
    "checkpoint-metadata": ("ok", "loaded", "tests/models/learning/test_fuzz_files.py"),
}


def fuzz_markdown(result: str) -> Callable[[], str]:
    """The fuzzers' counts of a `benchmarks/slow_suite.py` result (10,000 examples each; prompts three ways)."""

    def make() -> str:
        doc = _read(result)
        lines = [
            "| input | test | examples | accepted | refused with one line | tracebacks | hangs (> 60 s) | lost rows | run |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for fuzz in doc["fuzz"]:
            ok, word, test = FUZZ_INPUTS[fuzz["input"]]
            c = fuzz["counts"]
            lost = str(c.get("lost", 0)) if fuzz["input"] == "trials.csv" else "—"
            n = f"{fuzz['examples'] // 3:,} texts × 3 ways" if fuzz["input"] == "prompts" else f"{fuzz['examples']:,}"
            lines.append(
                f"| {fuzz['input']} | `{test}` | {n} | {c.get(ok, 0):,} {word} | "
                f"{c.get('refused', 0):,} | {c.get('traceback', 0)} | {fuzz['hangs']} | {lost} | {_clock(fuzz['seconds'])} |"
            )
        return "\n".join(lines) + "\n"

    return make


PAPER_BASELINES = ("vgn", "giga", "giga-hr", "edge-grasp", "vn-edge-grasp")  # the paper's figure, beside TARGO-Net
PAPER_NETWORKS = (*PAPER_BASELINES, "targo-net")
EDGES, GRIDS = ("edge-grasp", "vn-edge-grasp"), ("vgn", "giga", "giga-hr")
# beside w/o SC, the comparison's networks without completion (GIGA and GIGA-HR complete the scene's occupancy)
NO_COMPLETION = ("vgn", "edge-grasp", "vn-edge-grasp")

Finding = tuple[str, bool | None]  # what was measured, and whether it agrees (None: a planner it needs not run)


def _declines(level: dict, names: tuple[str, ...]) -> dict[str, float]:
    """The decline from the first to the last bin, in points, of those of `names` the level ran."""
    d = level["declines"]
    return {n: d[n]["decline_points"] for n in names if n in d and d[n]["decline_points"] is not None}


def _judged(text: str, verdict: bool, ran: Iterable[str], needs: tuple[str, ...], settled: bool = False) -> Finding:
    """`verdict` where every planner of `needs` ran, else None with the ones that did not, unless the
    planners that ran already settle it as a no (`settled`: one of them fails a finding about all)."""
    ran = set(ran)
    missing = [NAMES.get(n, n) for n in needs if n not in ran]
    if not missing:
        return text, verdict
    return f"{text} ({_names(missing)} not run)", (False if settled else None)


def _decline_findings(level: dict) -> list[Finding]:
    """The paper's four findings on the declines, each judged only where every planner it names ran."""
    d = _declines(level, PAPER_NETWORKS)
    text = ", ".join(f"{NAMES.get(n, n)} {v:.0f}" for n, v in sorted(d.items(), key=lambda kv: -kv[1]))
    edges, grids = [d[n] for n in EDGES if n in d], [d[n] for n in GRIDS if n in d]
    others = [v for n, v in d.items() if n not in EDGES]
    baselines = [v for n, v in d.items() if n != "targo-net"]
    tn = d.get("targo-net")
    return [
        _judged(
            text or "none",
            bool(baselines) and min(baselines) > 0,
            level["all"],
            PAPER_BASELINES,
            settled=bool(baselines) and min(baselines) <= 0,
        ),
        _judged(
            f"the edge networks {', '.join(f'{v:.0f}' for v in edges) or '—'}",
            bool(edges and others) and min(edges) > max(others),
            level["all"],
            PAPER_NETWORKS,
        ),
        _judged(
            f"VGN and the GIGAs {', '.join(f'{v:.0f}' for v in grids) or '—'}",
            bool(grids and edges) and tn is not None and tn < min(grids) <= max(grids) < min(edges),
            level["all"],
            PAPER_NETWORKS,
            settled=bool(grids) and tn is not None and tn >= min(grids),  # more grids only lower their least
        ),
        _judged(
            f"{NAMES['targo-net']} {'—' if tn is None else f'{tn:.0f}'}",
            tn is not None and bool(baselines) and tn < min(baselines),
            level["all"],
            PAPER_NETWORKS,
            settled=tn is not None and bool(baselines) and tn >= min(baselines),
        ),
    ]


def _against(level: dict, name: str) -> Finding:
    """TARGO-Net against `name` over all the cases and at hard: (the figures, ahead with p < 0.05 overall)."""
    row = (level.get("comparisons") or {}).get("against", {}).get(name)
    if not row:
        return f"{NAMES.get(name, name)} not run", None
    c, h = row["all"], row["hard"]
    text = f"{points(c['difference'])}, p = {p_value(c['mcnemar_p'])} (hard {points(h['difference'])}, p = {p_value(h['mcnemar_p'])})"
    return text, c["difference"] > 0 and c["mcnemar_p"] < 0.05


def _no_sc_finding(level: dict) -> Finding:
    """TARGO-Net w/o SC's GSR over all cases against the other networks without completion."""
    gsr = {n: level["all"][n]["gsr"] for n in ("targo-net-no-sc", *NO_COMPLETION) if n in level["all"]}
    text = ", ".join(f"{NAMES.get(n, n)} {100 * g:.1f}%" for n, g in sorted(gsr.items(), key=lambda kv: -kv[1]))
    others = [g for n, g in gsr.items() if n != "targo-net-no-sc"]
    ahead = "targo-net-no-sc" in gsr and bool(others) and gsr["targo-net-no-sc"] > max(others)
    return _judged(text or "none", ahead, level["all"], ("targo-net-no-sc", *NO_COMPLETION))


PAPER_FINDINGS = (
    "Every baseline declines from bin [0, 0.1) to [0.8, 0.9) (points)",
    "EdgeGraspNet and VN-EdgeGraspNet decline the most, up to 30 points (no scene context)",
    "VGN, GIGA and GIGA-HR about 20: between the edge networks and TARGO-Net",
    "TARGO-Net declines the least, 7 points",
    "TARGO-Net ahead of GIGA (TARGO-Net − GIGA)",
    "TARGO-Net w/o SC the best model without shape completion under depth noise (GSR, all cases)",
)
VERDICTS = {True: "yes", False: "**no**", None: "not measured"}


def paper_findings_markdown(result: str) -> Callable[[], str]:
    """The paper's findings one by one, against a `benchmarks/paper_comparison.py` result at each depth noise:
    what was measured and whether it agrees (the sign of a decline, an order, a paired p < 0.05), or that a
    planner it needs has not run."""

    def make() -> str:
        doc = _read(result)
        levels = [lv for lv in ("sigma_2mm", "sigma_5mm") if lv in doc]
        found = {lv: [*_decline_findings(doc[lv]), _against(doc[lv], "giga"), _no_sc_finding(doc[lv])] for lv in levels}
        head = [f"σ {lv[6]} mm" for lv in levels]
        lines = ["| the paper | " + " | ".join(head) + " |", "|---" * (len(levels) + 1) + "|"]
        for i, finding in enumerate(PAPER_FINDINGS):
            cells = [f"{VERDICTS[found[lv][i][1]]}: {found[lv][i][0]}" for lv in levels]
            lines.append("| " + " | ".join([finding, *cells]) + " |")
        return "\n".join(lines) + "\n"

    return make


def comparison_bins_markdown(result: str) -> Callable[[], str]:
    """One depth noise of a `paper_comparison.py` result ("file.json#sigma_2mm"): each planner's GSR per 0.1
    occlusion bin, over all the cases, and its decline from the first bin to the last, in points."""

    def make() -> str:
        level = _read(result)
        bins = list(next(iter(level["gsr_per_bin"].values())))
        lines = ["| planner | " + " | ".join(bins) + " | all | decline |", "|---" * (len(bins) + 3) + "|"]
        for name, per_bin in level["gsr_per_bin"].items():
            cells = [f"{100 * g:.0f}" if g is not None else "—" for g in per_bin.values()]
            every, decline = level["all"][name], level["declines"][name]["decline_points"]
            cells += [f"{every['successes']}/{every['trials']}", "—" if decline is None else f"{decline:.0f}"]
            lines.append("| " + " | ".join([NAMES.get(name, name), *cells]) + " |")
        return "\n".join(lines) + "\n"

    return make


PROTOCOL_AIM = {"easy": 48, "medium": 42, "hard": 35}  # TARGO-Net's successes of 50 per level aimed at


def comparison_aims_markdown(result: str) -> Callable[[], str]:
    """The comparison's aims against a `paper_comparison.py` result: TARGO-Net ahead of every baseline at hard
    with paired p < 0.05 at each depth noise, and its successes per level in the sim protocol."""

    def make() -> str:
        doc = _read(result)
        lines = ["| aim | measured | met |", "|---|---|---|"]
        for lv in ("sigma_2mm", "sigma_5mm"):
            against = ((doc.get(lv) or {}).get("comparisons") or {}).get("against", {})
            if not against:
                continue
            hard = {n: row["hard"] for n, row in against.items() if n != "targo-net-no-sc"}
            text = ", ".join(
                f"{NAMES.get(n, n)} {points(c['difference'])} (p = {p_value(c['mcnemar_p'])})" for n, c in hard.items()
            )
            behind = all(c["difference"] > 0 and c["mcnemar_p"] < 0.05 for c in hard.values())
            text, met = _judged(text, behind, against, ("antipodal", *PAPER_BASELINES), settled=not behind)
            lines.append(
                f"| TARGO-Net ahead of every baseline at hard, σ {lv[6]} mm, p < 0.05 | {text} | {VERDICTS[met]} |"
            )
        levels = ((doc.get("protocol") or {}).get("planners") or {}).get("targo-net")
        if levels:
            got = [levels[lv]["successes"] for lv in PROTOCOL_AIM]
            aim = "/".join(str(v) for v in PROTOCOL_AIM.values())
            met = all(g >= a for g, a in zip(got, PROTOCOL_AIM.values()))
            measured = "/".join(str(g) for g in got)
            lines.append(
                f"| TARGO-Net in the sim protocol at least {aim} of 50 | {measured} | {'yes' if met else '**no**'} |"
            )
        return "\n".join(lines) + "\n"

    return make


ROUND_ORDER = ("targo-net-lite", "targo-net-no-sc", "giga", "vgn", "giga-hr", "edge-grasp", "vn-edge-grasp",
               "targo-net-faithful")  # fmt: skip
ROUND_NAMES = {**NAMES, "targo-net-lite": "TARGO-Net lite", "targo-net-faithful": "TARGO-Net, the paper's sizes"}


def round_markdown(folder: str) -> Callable[[], str]:
    """The comparison round's networks from their metrics files (copied into `folder` of the results when a
    pass ends): the start's and each epoch's validation GSR and loss, and whether an epoch beat the start
    (the file `scripts/ship_round.py` ships)."""

    def make() -> str:
        import csv

        lines = [
            "| network | start: val GSR, loss | each epoch: steps, val GSR, loss | beat its start |",
            "|---|---|---|---|",
        ]
        for name in ROUND_ORDER:
            path = RESULTS / folder / f"{name}.grasp.metrics.csv"
            if not path.exists():
                continue
            rows = list(csv.DictReader(path.open(newline="")))

            def gsr(r: dict) -> str:
                n = int(r["val_cases"])
                return f"{round(float(r['val_gsr']) * n)}/{n} ({100 * float(r['val_gsr']):.1f}%), {float(r['val_loss']):.3f}"

            epochs = "; ".join(f"{r['epoch']}: {int(r['steps']):,} steps, {gsr(r)}" for r in rows[1:]) or "—"
            best = max(rows, key=lambda r: float(r["val_gsr"]))
            beat = "yes" if rows[1:] and float(best["val_gsr"]) > float(rows[0]["val_gsr"]) else "no"
            lines.append(f"| {ROUND_NAMES.get(name, name)} | {gsr(rows[0])} | {epochs} | {beat} |")
        return "\n".join(lines) + "\n"

    return make

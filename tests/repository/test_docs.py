"""The README and the manual: short enough to read, their links resolve, the tables that mirror the code are
the code's, and the repository names no document a reader of it cannot open."""

import json
import re
import subprocess

import pytest
from conftest import REPO as REPO_ROOT

from targo import doc_tables

ROOT = REPO_ROOT
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_the_readme_is_short_and_points_to_the_manual():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200, len(lines)
    assert "make test" in "\n".join(lines)
    for page in (ROOT / "docs").glob("*.md"):
        assert f"(docs/{page.name})" in "\n".join(lines), f"the README does not list {page.name}"


def test_every_relative_link_resolves():
    for page in PAGES:
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", page.read_text()):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.name}: {target}"


def test_the_tables_that_mirror_the_code_are_the_code():
    """Every generated table of the README and the manual is what the code and the result files give now."""
    for page in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        text = page.read_text()
        fresh, changed = doc_tables.stale(text)
        assert not changed, f"{page.name}: {changed} differ from the code; run python -m targo.doc_tables"
    found = "".join(p.read_text() for p in [*PAGES, ROOT / "README.md"])
    for name in doc_tables.TABLES:
        assert f"<!-- {name} -->" in found, name


def test_a_stale_table_is_found_and_rewritten():
    text = "x\n<!-- exit-codes -->\n| 0 | gone |\n<!-- /exit-codes -->\ny\n"
    fresh, changed = doc_tables.stale(text)
    assert changed == ["exit-codes"]
    assert "| 143 |" in fresh and "gone" not in fresh and fresh.startswith("x\n") and fresh.endswith("y\n")
    assert doc_tables.stale(fresh)[1] == []


def test_no_file_cites_an_outside_document_or_a_numbered_round_of_work():
    outside = [n + ".md" for n in ("model_spec", "sim_pipeline", "ecosystem", "install_notes", "DESIGN")]
    numbered = re.compile(r"\b(session|round|issue) \d+\b", re.I)
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    bad = []
    for name in files:
        path = ROOT / name
        if (
            name == "tests/repository/test_docs.py"
            or name == "CHANGELOG.md"
            or path.suffix not in {".py", ".md", ".toml", ".sh", ".txt", ""}
        ):
            continue
        if not path.is_file():
            continue
        text = path.read_text(errors="replace")
        bad += [f"{name}: {o}" for o in outside if o in text]
        bad += [f"{name}: {m.group(0)}" for m in numbered.finditer(text)]
    assert not bad, bad


def _cell_blocks(page: str) -> list[dict]:
    """Every indented TOML block of a manual page that starts with `[cell]` (the "..." lines left out)."""
    import tomllib

    blocks, current = [], None
    for line in (ROOT / "docs" / page).read_text().splitlines() + [""]:
        if line.startswith("    ") and (current is not None or line.strip() == "[cell]"):
            current = (current or []) + ([] if line.strip() == "..." else [line[4:]])
        elif current is not None and line.strip() == "":
            blocks.append(tomllib.loads("\n".join(current)))
            current = None
    return blocks


def test_the_manual_describes_one_lab_cell_with_the_codes_safety_defaults():
    import tomllib

    from targo.drivers.safety import SafetySection

    example = tomllib.loads((ROOT / "examples" / "lab-ur5.toml").read_text())
    blocks = [b for b in _cell_blocks("real-cell.md") + _cell_blocks("cells.md") if b["cell"]["name"] == "lab-ur5"]
    assert len(blocks) == 2  # one on each page
    for block in blocks:
        for section in ("workspace", "container"):
            assert block[section] == example[section], (section, block[section])
        assert block["calibration"]["camera_guess"] == example["calibration"]["camera_guess"]
        assert block["cell"]["calibration"] == example["cell"]["calibration"] == "calibration/lab-ur5.json"
        for key, value in block.get("safety", {}).items():
            assert value == getattr(SafetySection(), key), (
                f"[safety] {key} = {value} in the manual, {getattr(SafetySection(), key)} in the code"
            )


def test_every_default_the_manual_names_is_the_codes():
    """A config line the manual comments as "the default" (in any page's or example's TOML) holds the value
    of that section's dataclass; the section table itself is written from the code (doc_tables)."""
    import tomllib

    from targo.protocols.cell_config import SECTION_TYPES

    code = {name: cls() for name, cls in SECTION_TYPES.items()}
    named, wrong = 0, []
    for path in [*(ROOT / "docs").glob("*.md"), *(ROOT / "examples").glob("*.toml"), ROOT / "README.md"]:
        section = None
        for line in path.read_text().splitlines():
            head = re.match(r"\s*\[(\w+)\]", line)
            if head:
                section = head.group(1)
            m = re.match(r"\s*#?\s*(\w+) = ([^#]+?)\s+#.*\bthe default\b", line)
            if m and section in code:
                named += 1
                value = tomllib.loads(f"v = {m.group(2)}")["v"]
                if value != getattr(code[section], m.group(1)):
                    wrong.append(
                        f"{path.name}: [{section}] {m.group(1)} = {value}, the code's is {getattr(code[section], m.group(1))}"
                    )
    assert named >= 2 and not wrong, wrong


def test_the_architecture_page_names_every_module_and_no_other():
    """docs/architecture.md's table names each package's modules: every .py file there (but __init__),
    and none that is not."""
    wrong = []
    for line in (ROOT / "docs" / "architecture.md").read_text().splitlines():
        m = re.match(r"\| `([\w/]+)/` \| `targo[\w.]*`", line)
        if not m:
            continue
        folder = ROOT / m.group(1)
        named = set(re.findall(r"\b(\w+)\.py\b", line.split("|")[3]))
        if m.group(1) == "targo_cli":
            named = {n for n in named if not n.startswith("cmd_")} | {p.stem for p in folder.glob("cmd_*.py")}
        actual = {p.stem for p in folder.glob("*.py")} - {"__init__"}
        wrong += [f"{m.group(1)}/{n}.py named but not there" for n in sorted(named - actual)]
        wrong += [f"{m.group(1)}/{n}.py there but not named" for n in sorted(actual - named)]
    assert not wrong, wrong


def test_the_readmes_layout_names_the_folders_as_they_are():
    """The README's layout block: each folder it names exists, and each package folder is named."""
    text = (ROOT / "README.md").read_text()
    named = set(re.findall(r"^    ([\w/]+)/\s", text, re.M))
    assert named, "the README has no layout block"
    packages = {"core", "drivers", "calibration", "protocols", "models", "targo_cli", "checkpoints", "tests"}
    assert packages <= named, packages - named
    assert all((ROOT / n).is_dir() for n in named), [n for n in named if not (ROOT / n).is_dir()]


def test_the_findings_sentence_says_what_the_paired_comparisons_separate(tmp_path, monkeypatch):
    """The README's findings are written from the comparisons: p < 0.05 ahead or behind by the sign of the
    difference, the rest not separated; a level where nothing separates is left out, hard and overall never."""
    from targo import result_tables

    def c(d, p):
        return {"difference": d, "mcnemar_p": p, "difference_ci95": [d - 0.1, d + 0.1]}

    against = {
        "vgn": {"easy": c(0.1, 0.2), "medium": c(0.1, 0.3), "hard": c(0.2, 0.001), "all": c(0.1, 0.01)},
        "giga": {"easy": c(-0.1, 0.04), "medium": c(0.0, 1.0), "hard": c(0.05, 0.5), "all": c(-0.01, 0.9)},
    }
    (tmp_path / "r.json").write_text(json.dumps({"trials_per_level": 20, "comparisons": {"against": against}}))
    monkeypatch.setattr(result_tables, "RESULTS", tmp_path)
    text = result_tables.findings_markdown("r.json")()
    assert text.startswith(
        "At hard TARGO-Net is ahead of VGN (+20.0, p = 0.001); not separated from GIGA (+5.0, p = 0.5). "
        "Over all 60 trials TARGO-Net is ahead of VGN (+10.0, p = 0.01); not separated from GIGA (−1.0, p = 0.9). "
        "At easy TARGO-Net is behind GIGA (−10.0, p = 0.04); not separated from VGN (+10.0, p = 0.2)."
    ), text
    assert "At medium" not in text


def test_the_paper_findings_are_read_from_the_comparison_one_by_one(tmp_path, monkeypatch):
    """docs/benchmark.md's finding-by-finding table: each of the paper's findings agrees or not by the
    measured declines, GSRs and paired comparisons, per depth noise."""
    from targo import result_tables

    def level(declines: dict, gsr: dict, giga: tuple) -> dict:
        c = {"difference": giga[0], "mcnemar_p": giga[1], "difference_ci95": [0, 0]}
        return {
            "declines": {n: {"decline_points": v} for n, v in declines.items()},
            "all": {n: {"gsr": gsr.get(n, 0.3)} for n in {*declines, *gsr}},
            "comparisons": {"against": {"giga": {"all": c, "hard": c}}},
        }

    as_paper = {"edge-grasp": 30, "vn-edge-grasp": 28, "vgn": 20, "giga": 18, "giga-hr": 21, "targo-net": 7}
    not_paper = {**as_paper, "edge-grasp": 15, "targo-net": 19}
    gsr = {"targo-net-no-sc": 0.6, "vgn": 0.5, "edge-grasp": 0.4, "targo-net": 0.7}
    doc = {
        "sigma_2mm": level(as_paper, gsr, (0.1, 0.001)),
        "sigma_5mm": level(not_paper, {**gsr, "vgn": 0.65}, (0.02, 0.3)),
    }
    (tmp_path / "p.json").write_text(json.dumps(doc))
    monkeypatch.setattr(result_tables, "RESULTS", tmp_path)
    # a comparison still under way: a finding that needs a planner not yet run is not judged
    partial = {n: v for n, v in as_paper.items() if n not in ("giga-hr", "vn-edge-grasp")}
    flatter_giga = {**partial, "giga": 5}  # a baseline that ran declines less than TARGO-Net: settled
    (tmp_path / "q.json").write_text(
        json.dumps(
            {"sigma_2mm": level(partial, gsr, (0.1, 0.001)), "sigma_5mm": level(flatter_giga, gsr, (0.1, 0.001))}
        )
    )
    rows = result_tables.paper_findings_markdown("q.json")().splitlines()[2:]
    verdicts = [[cell.split(":")[0].strip() for cell in row.split(" | ")[1:]] for row in rows]
    assert verdicts == [
        ["not measured", "not measured"],
        ["not measured", "not measured"],
        ["not measured", "**no**"],  # TARGO-Net's 7 above GIGA's 5 however GIGA-HR comes out
        ["not measured", "**no**"],
        ["yes", "yes"],
        ["not measured", "not measured"],
    ]
    assert "(GIGA-HR and VN-EdgeGraspNet not run)" in rows[0] and "(VN-EdgeGraspNet not run)" in rows[5]
    rows = result_tables.paper_findings_markdown("p.json")().splitlines()[2:]
    verdicts = [[cell.split(":")[0].strip() for cell in row.split(" | ")[1:]] for row in rows]
    assert verdicts == [
        ["yes", "yes"],
        ["yes", "**no**"],  # EdgeGraspNet's 15 below VGN's 20
        ["yes", "**no**"],  # TARGO-Net's 19 above GIGA's 18
        ["yes", "**no**"],
        ["yes", "**no**"],  # +2 points, p = 0.3
        ["yes", "**no**"],  # VGN's 65% above w/o SC's 60%
    ]
    assert "EdgeGraspNet 30" in rows[0] and "TARGO-Net lite 7" in rows[3]


def test_the_comparison_s_bins_table_is_one_noise_level_of_the_result(tmp_path, monkeypatch):
    from targo import result_tables

    def level(tn: list, vgn: list) -> dict:
        bins = {
            "targo-net": dict(zip(("[0.0, 0.1)", "[0.1, 0.2)"), tn)),
            "vgn": dict(zip(("[0.0, 0.1)", "[0.1, 0.2)"), vgn)),
        }
        every = {n: {"successes": round(50 * sum(v)), "trials": 100} for n, v in (("targo-net", tn), ("vgn", vgn))}
        declines = {n: {"decline_points": 100 * (v[0] - v[1])} for n, v in (("targo-net", tn), ("vgn", vgn))}
        return {"gsr_per_bin": bins, "all": every, "declines": declines}

    doc = {"sigma_2mm": level([0.9, 0.8], [0.8, 0.5]), "sigma_5mm": level([0.7, 0.7], [0.6, 0.2])}
    (tmp_path / "p.json").write_text(json.dumps(doc))
    monkeypatch.setattr(result_tables, "RESULTS", tmp_path)
    assert result_tables.comparison_bins_markdown("p.json#sigma_5mm")().splitlines()[2:] == [
        "| TARGO-Net lite | 70 | 70 | 70/100 | 0 |",
        "| VGN | 60 | 20 | 40/100 | 40 |",
    ]


def test_the_comparison_s_aims_are_met_only_when_every_baseline_is_behind_at_hard(tmp_path, monkeypatch):
    from targo import result_tables

    def c(d, p):
        return {"difference": d, "mcnemar_p": p, "difference_ci95": [0, 0]}

    baselines = ("antipodal", "vgn", "giga", "giga-hr", "edge-grasp", "vn-edge-grasp")
    ahead = {n: {"hard": c(0.2, 0.001)} for n in baselines} | {"targo-net-no-sc": {"hard": c(0, 1)}}
    doc = {
        "sigma_2mm": {"comparisons": {"against": ahead}},
        "sigma_5mm": {"comparisons": {"against": {**ahead, "giga": {"hard": c(0.1, 0.2)}}}},
        "protocol": {
            "planners": {"targo-net": {lv: {"successes": s} for lv, s in zip(("easy", "medium", "hard"), (49, 42, 30))}}
        },
    }
    (tmp_path / "p.json").write_text(json.dumps(doc))
    monkeypatch.setattr(result_tables, "RESULTS", tmp_path)
    rows = result_tables.comparison_aims_markdown("p.json")().splitlines()[2:]
    assert [r.rsplit("|", 2)[-2].strip() for r in rows] == ["yes", "**no**", "**no**"]  # GIGA p = 0.2; hard 30 < 35
    assert "w/o SC" not in rows[0] and "| 49/42/30 |" in rows[2]
    unfinished = {n: row for n, row in ahead.items() if n != "giga-hr"}  # GIGA-HR not yet run: not judged
    (tmp_path / "q.json").write_text(json.dumps({"sigma_5mm": {"comparisons": {"against": unfinished}}}))
    rows = result_tables.comparison_aims_markdown("q.json")().splitlines()[2:]
    assert len(rows) == 1 and rows[0].endswith("(GIGA-HR not run) | not measured |")
    unfinished["vgn"] = {"hard": c(0.05, 0.3)}  # one that ran is not behind: the aim is already missed
    (tmp_path / "q.json").write_text(json.dumps({"sigma_5mm": {"comparisons": {"against": unfinished}}}))
    rows = result_tables.comparison_aims_markdown("q.json")().splitlines()[2:]
    assert rows[0].endswith("(GIGA-HR not run) | **no** |")


def test_the_round_table_says_which_pass_beat_its_start(tmp_path, monkeypatch):
    from targo import result_tables

    head = "epoch,steps,labels,labels_per_s,train_loss,val_loss,val_accuracy,val_balanced_accuracy,val_gsr,val_cases,seconds\n"
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "vgn.grasp.metrics.csv").write_text(
        head + "0,0,0,,,0.3,0,0,0.5,300,1\n1,10,5,1,0.2,0.25,0,0,0.6,300,2\n"
    )
    (tmp_path / "r" / "giga.grasp.metrics.csv").write_text(
        head + "0,0,0,,,0.3,0,0,0.5,300,1\n1,10,5,1,0.2,0.2,0,0,0.5,300,2\n"
    )
    (tmp_path / "r" / "giga-hr.grasp.metrics.csv").write_text(head + "0,0,0,,,0.3,0,0,0.5,300,1\n")
    monkeypatch.setattr(result_tables, "RESULTS", tmp_path)
    rows = result_tables.round_markdown("r")().splitlines()[2:]
    assert [r.split(" | ")[0] for r in rows] == ["| GIGA", "| VGN", "| GIGA-HR"]  # the round's order
    assert [r.rsplit("|", 2)[-2].strip() for r in rows] == ["no", "yes", "no"]  # a tie is no; no epoch is no
    assert "1: 10 steps, 180/300 (60.0%), 0.250" in rows[1] and "| — |" in rows[2]


def test_the_suite_sentence_gives_every_run_and_whether_each_met_the_aim(tmp_path, monkeypatch):
    from targo import result_tables

    run = {"commit": "abcdef0123", "date": "2026-01-01", "cpu_count": 2, "tests": 10, "ci_s": 400.0}
    (tmp_path / "a.json").write_text(json.dumps({**run, "pytest_s": 290.0, "load_average_at_start": 1.0}))
    (tmp_path / "b.json").write_text(json.dumps({**run, "pytest_s": 310.0, "load_average_at_start": 3.0}))
    (tmp_path / "c.json").write_text(
        json.dumps({**run, "commit": "0000000", "pytest_s": 1, "load_average_at_start": 0})
    )
    monkeypatch.setattr(result_tables, "RESULTS", tmp_path)
    text = result_tables.suite_markdown("a.json", "b.json")()
    assert (
        "2 fresh clones of commit abcdef0" in text
        and "in 4:50 and 5:10 (the aim: at most 5 minutes, met in 1 of" in text
    )
    assert "met)" in result_tables.suite_markdown("a.json")() and "not met)" in result_tables.suite_markdown("b.json")()
    with pytest.raises(ValueError):
        result_tables.suite_markdown("a.json", "c.json")()

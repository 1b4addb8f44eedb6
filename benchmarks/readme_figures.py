"""The README's quoted figures, from the commands that print them, on the current code.

A figure block of a Markdown file sits between two marker lines::

    <!-- figures: NAME (python benchmarks/readme_figures.py) -->
    ...
    <!-- end figures: NAME -->

Each block has a runner here that runs the commands the block shows and renders the block from
their outputs. So the quoted numbers are always some command's output and say which:

    python benchmarks/readme_figures.py           # print each block as the current code makes it
    python benchmarks/readme_figures.py --check   # exit 1 naming each block whose figures changed
    python benchmarks/readme_figures.py --write   # rewrite the blocks in place (after a code change)

``tests/benchmarks/test_readme_figures.py`` runs ``--check``: a change of the code that changes a quoted
figure fails the tests until the blocks are regenerated with ``--write`` (one command). A decimal
figure counts as unchanged when it moved by at most one unit of its last quoted digit (evo's
rmse is quoted to the micrometre, and another machine's BLAS and gtsam build move its last digit);
the words and every whole number (poses, hypotheses) must match exactly.

Blocks: ``own-data`` (README, "Your own data"): examples/kitti_two_passes.py, then import, match,
evaluate and export exactly as the README shows them, and evo's APE of the exported files (evo's
Python API, what ``evo_ape tum GT EST --align`` computes). Needs the shared KITTI poses and evo
(the ``test`` extra). Wall-clock times are left out: they are no figure of the code.
"""

from __future__ import annotations

import argparse
import difflib
import json
import re
import subprocess
import sys
import tempfile
import textwrap
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT.parent / "shared" / "data" / "kitti_odometry_poses"
MARKER = re.compile(r"^<!-- figures: (?P<name>[\w-]+) .*-->\n(?P<body>.*?)^<!-- end figures: (?P=name) -->$",
                    re.MULTILINE | re.DOTALL)


def _deformap(args: list[str], cwd: Path) -> str:
    """Run ``deformap ARGS`` in ``cwd`` as a user would; its terminal lines (stderr)."""
    done = subprocess.run([sys.executable, "-m", "deformap", *args], cwd=cwd, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"deformap {' '.join(args)} failed ({done.returncode}): {done.stderr.strip()}")
    return done.stderr


def _evo_ape(gt: Path, est: Path) -> tuple[float, int]:
    """evo's APE rmse (m) of the translation after SE(3) Umeyama alignment, and the poses it
    associated: what ``evo_ape tum GT EST --align`` prints."""
    from evo.core import metrics, sync
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt))
    traj = file_interface.read_tum_trajectory_file(str(est))
    ref, traj = sync.associate_trajectories(ref, traj)
    traj.align(ref)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, traj))
    return float(ape.get_statistic(metrics.StatisticsType.rmse)), int(traj.num_poses)


def _concatenate(first: Path, second: Path, out: Path) -> Path:
    lines = first.read_text().splitlines() + [ln for ln in second.read_text().splitlines() if not ln.startswith("#")]
    out.write_text("\n".join(lines) + "\n")
    return out


def own_data(work: Path) -> str:
    """The README's worked example, run in ``work``; the block with its figures."""
    if not (KITTI / "poses" / "00.txt").is_file():
        raise SystemExit(f"own-data: the shared KITTI poses are absent ({KITTI})")
    subprocess.run([sys.executable, str(ROOT / "examples" / "kitti_two_passes.py"), "--out", str(work), "--seed", "0",
                    "--data", str(KITTI)], check=True, capture_output=True)
    for p in ("query", "reference"):
        _deformap(["import", f"{p}_est.txt", "--times", f"{p}_est.times.txt", "--descriptors", f"{p}_desc.npz",
                   "--ground-truth", f"{p}_gt.tum", "--downsample", "--name", p, "-o", f"{p}.npz"], work)
    _deformap(["match", "query.npz", "reference.npz", "-o", "match.json", "-q"], work)
    _deformap(["evaluate", "match.json", "query.npz", "reference.npz", "--json", "eval.json"], work)
    _deformap(["export", "match.json", "query.npz", "reference.npz", "--rank", "1", "-o", "exported", "--format",
               "tum"], work)
    matched = json.loads((work / "match.json").read_text())
    judged = json.loads((work / "eval.json").read_text())
    hypotheses = matched["hypotheses"]
    constraints = len(hypotheses[0]["constraints"]) if hypotheses else 0
    p1, r1, f1 = (judged[k]["1"] for k in ("precision", "recall", "f_measure"))
    evo = {p: _evo_ape(work / f"{p}_gt.tum", work / "exported" / f"{p}.tum") for p in ("query", "reference")}
    both, _ = _evo_ape(_concatenate(work / "reference_gt.tum", work / "query_gt.tum", work / "both_gt.tum"),
                       _concatenate(work / "exported" / "reference.tum", work / "exported" / "query.tum",
                                    work / "both_est.tum"))
    ate = judged["ate"]["rank_1"]
    n = len(hypotheses)
    plural = "hypothesis" if n == 1 else "hypotheses"
    held = "one loop constraint" if constraints == 1 else f"{constraints} loop constraints"
    bent = ("so it places the maps without bending them" if constraints == 1
            else "which bend both maps onto each other")

    def tail(text: str, comment: str) -> str:
        return f"{text:<70}# {comment}".rstrip()

    lines = [
        "```bash",
        "python examples/kitti_two_passes.py --out out/own-data --seed 0 && cd out/own-data",
        "for p in query reference; do",
        "  deformap import ${p}_est.txt --times ${p}_est.times.txt --descriptors ${p}_desc.npz \\",
        "      --ground-truth ${p}_gt.tum --downsample --name $p -o $p.npz",
        "done",
        tail("deformap match query.npz reference.npz -o match.json", f"{n} {plural}"),
        tail("deformap evaluate match.json query.npz reference.npz --json eval.json",
             f"P@1 {p1:.3f} R@1 {r1:.3f} F@1 {f1:.3f}"),
        "deformap export match.json query.npz reference.npz --rank 1 -o exported --format tum",
        tail("evo_ape tum query_gt.tum exported/query.tum --align",
             f"rmse {evo['query'][0]:.6f} m ({evo['query'][1]} poses)"),
        tail("evo_ape tum reference_gt.tum exported/reference.tum --align",
             f"rmse {evo['reference'][0]:.6f} m ({evo['reference'][1]} poses)"),
        "```",
    ]
    prose = [
        "`evaluate` also printed the trajectory error of the rank-1 merged map after one SE(2) alignment of "
        f"both maps together: query {ate['query_m']:.2f} m, reference {ate['reference_m']:.2f} m, both "
        f"{ate['merged_m']:.2f} m (evo on the two files concatenated: {both:.6f} m). The rank-1 hypothesis "
        f"holds {held}, {bent}.",
        "Every figure above is printed by these commands on the current code: `python "
        "benchmarks/readme_figures.py --write` reruns them and rewrites this block (`--check` says whether "
        "it is current; the test suite runs it).",
    ]
    for paragraph in prose:  # wrapped at 100 columns, never inside a `code span`
        kept = re.sub(r"`[^`]*`", lambda m: m.group(0).replace(" ", "\0"), paragraph)
        wrapped = textwrap.fill(kept, width=100, break_on_hyphens=False, break_long_words=False)
        lines += ["", wrapped.replace("\0", " ")]
    return "\n".join(lines) + "\n"


RUNNERS: dict[str, tuple[Path, Callable[[Path], str]]] = {"own-data": (ROOT / "README.md", own_data)}
"""Block name -> (the file holding it, its runner: work folder -> block text)."""


DECIMAL = re.compile(r"-?\d+\.\d+")


def same_figures(quoted: str, printed: str) -> bool:
    """Whether ``printed`` says what ``quoted`` says: the same text around the decimal figures,
    and each decimal figure quoted to the same number of places within one unit of its last place
    (2.789087 and 2.789088 agree; 2.789087 and 2.789089, or 0.997 and 0.9970, do not)."""
    if DECIMAL.split(quoted) != DECIMAL.split(printed):
        return False
    pairs = zip(DECIMAL.findall(quoted), DECIMAL.findall(printed), strict=True)
    for a, b in pairs:
        places = len(a.split(".")[1])
        if places != len(b.split(".")[1]) or abs(int(a.replace(".", "")) - int(b.replace(".", ""))) > 1:
            return False
    return True


def blocks(path: Path) -> dict[str, str]:
    """The figure blocks of a Markdown file: name -> body."""
    return {m["name"]: m["body"] for m in MARKER.finditer(path.read_text())}


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the body of block ``name`` replaced by ``body``."""
    def swap(m: re.Match[str]) -> str:
        return m.group(0).replace(m["body"], body, 1) if m["name"] == name else m.group(0)

    return MARKER.sub(swap, text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="exit 1 if a block differs from what the commands print")
    mode.add_argument("--write", action="store_true", help="rewrite the blocks with what the commands print")
    parser.add_argument("--only", choices=sorted(RUNNERS), help="one block")
    args = parser.parse_args(argv)
    stale = []
    for name, (path, runner) in RUNNERS.items():
        if args.only and name != args.only:
            continue
        found = blocks(path)
        if name not in found:
            raise SystemExit(f"{path.name}: no figure block {name!r} (marker lines missing)")
        with tempfile.TemporaryDirectory() as work:
            body = runner(Path(work))
        if same_figures(found[name], body):
            print(f"{path.name}: block {name} is current")
            continue
        if args.write:
            from deformap.atomic import write_text

            write_text(path, replace_block(path.read_text(), name, body))
            print(f"{path.name}: block {name} rewritten")
        else:
            stale.append(name)
            sys.stdout.writelines(difflib.unified_diff(found[name].splitlines(True), body.splitlines(True),
                                                       f"{path.name} ({name}, quoted)", f"{name}, printed now"))
    if stale and args.check:
        print(f"stale figure blocks: {', '.join(stale)}; regenerate with python benchmarks/readme_figures.py --write")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

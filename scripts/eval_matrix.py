"""Evaluation matrix: where does the pipeline break, and why.

    .venv/bin/python scripts/eval_matrix.py --out eval_out                   # full matrix
    .venv/bin/python scripts/eval_matrix.py --out eval_out --quick           # 6 scenarios
    .venv/bin/python scripts/eval_matrix.py --out eval_out --group realism   # photos, look-alikes, timing, ...
    .venv/bin/python scripts/eval_matrix.py --out eval_out --only warm,dim

Two groups of scenarios: ``base`` (the original renders: flat shapes behind a still hand,
cameras in sync) and ``realism`` (real photographs, look-alikes beside the hand,
free-running cameras, blur, a moving palm with palm markers, pinches). Figures are scored
against the truth at the left camera's time: tip RMSE, tracked %, marker-frames tracked
more than 10 mm from the truth (wrong locks), the longest run of frames visible in both
views but not tracked, and for scenarios with a reference (the same take in sync or
sharp) the RMSE as a ratio of the reference's.

Each scenario is rendered once into ``OUT/<name>/session`` (reused while its spec and the
rendering code are unchanged), then calibrate -> tune-colors --auto -> run --no-render through
``handrecon.cli.main``; results go to ``OUT/<name>/result.json``, the table to
``OUT/matrix.md`` and a diagnosis of every missed goal (with evidence crops in
``OUT/<name>/evidence``) to ``OUT/diagnosis.md``. ``--table-only`` re-prints from the
stored results without running anything.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from handrecon.evaluate.matrix import diagnose, misses, reanalyse, run_scenario, scenarios, table
from handrecon.evaluate.matrix_scenarios import reseeded


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("eval_out"))
    ap.add_argument("--quick", action="store_true",
                    help="default, warm, moving, photo_market, late50, palm_move_1 only")
    ap.add_argument("--group", choices=("base", "realism"), default=None,
                    help="only the original scenarios (base) or the realism ones")
    ap.add_argument("--only", default="", help="comma-separated scenario names")
    ap.add_argument("--seed-offset", type=int, default=0,
                    help="render every chosen scenario anew with its seeds moved by this much (name_sN)")
    ap.add_argument("--list", action="store_true", help="list the scenarios and exit")
    ap.add_argument("--table-only", action="store_true", help="print the table from stored results")
    ap.add_argument("--reanalyse", action="store_true",
                    help="recompute figures and diagnosis from stored runs (no render, no pipeline)")
    args = ap.parse_args(argv)
    scns = scenarios(args.quick, args.group)
    if args.only:
        want = [s.strip() for s in args.only.split(",") if s.strip()]
        unknown = [w for w in want if w not in {s.name for s in scenarios()}]
        if unknown:
            print(f"unknown scenario(s): {', '.join(unknown)}", file=sys.stderr)
            return 2
        scns = [s for s in scenarios() if s.name in want]
    if args.seed_offset:
        scns = [reseeded(s, args.seed_offset) for s in scns]
    if args.list:
        for s in scns:
            print(f"{s.name:18s} [{s.group}] {s.note}  rig={s.rig_kwargs()}"
                  + (f"  reference={s.reference}" if s.reference else ""))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    t0 = time.monotonic()
    for s in scns:
        stored = args.out / s.name / "result.json"
        if args.table_only or args.reanalyse:
            r = reanalyse(s, args.out) if args.reanalyse else (
                json.loads(stored.read_text()) if stored.is_file() else None)
            if r is not None:
                results.append(r)
            continue
        print(f"[{time.strftime('%H:%M:%S')}] {s.name}: {s.note}", flush=True)
        r = run_scenario(s, args.out)
        results.append(r)
        print("  " + table_row_short(r), flush=True)
    tab = table(results)
    print()
    print(tab)
    diag = []
    by_name = {r["name"]: r for r in results}
    for r in results:
        miss = misses(r, by_name.get(r.get("reference") or ""))
        if not miss:
            continue
        diag.append(f"## {r['name']} ({r['note']}, run at {r.get('started')})")
        diag += [f"- MISS: {m}" for m in miss]
        diag += [f"  - {line}" for line in diagnose(r, args.out)]
        diag.append("")
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    (args.out / "matrix.md").write_text(f"# eval matrix, {stamp}\n\n{tab}\n")
    (args.out / "diagnosis.md").write_text(f"# diagnosis, {stamp}\n\n" + "\n".join(diag) + "\n")
    print(f"\n{len(results)} scenario(s) in {time.monotonic() - t0:.0f} s; "
          f"{sum(bool(misses(r, by_name.get(r.get('reference') or ''))) for r in results)} miss a goal; "
          f"see {args.out / 'diagnosis.md'}")
    return 0


def table_row_short(r: dict) -> str:
    sc = r.get("score") or {}
    steps = ", ".join(f"{k} rc={v['rc']} {v['s']:.0f}s" for k, v in r.get("steps", {}).items())
    return (f"render {r.get('render_s', 0):.0f}s; {steps}; tip {sc.get('tip_rmse', float('nan')):.2f} mm, "
            f"tracked {100 * sc.get('tracked', float('nan')):.1f} %, wrong >10 mm {sc.get('wrong_mm', '-')}, "
            f"longest untracked {sc.get('untracked_run', '-')}")


if __name__ == "__main__":
    sys.exit(main())

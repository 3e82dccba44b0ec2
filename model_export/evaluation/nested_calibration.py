"""The default bundle's calibration, chosen as the single MLP's was: nested held-out ECE.

    python -m model_export.evaluation.nested_calibration [--kinds none novelty sigmoid]

The default bundle (the seed ensemble of five MLPs on the encoder's feature, size and FPFH)
took the calibration kind that the nested loop chose for the single MLP before it (the novelty
temperature), its parameters fitted on the ensemble's own held-out predictions; the loop itself
had not been run for the ensemble (five times the MLP's fits). Here it is: for each kind, each
design family or rig of the wide set held out in turn (`bundles.wide.family_groups`), the
calibrated ensemble fitted on the rest (`bundles.wide.held_out_calibration`, the same function
`bundles.wide` chooses by), its accuracy and ECE on the group held out. The kind with the
lowest mean ECE is the one the loop picks. The foreign meshes reach nothing here.

A group's row is written to `--checkpoint` as soon as it is scored, so a stopped run resumes
where it stopped (on two cores a group takes about 1 min for `none`, 11 for `novelty`).
Writes reports/nested_calibration.{json,md}.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from model_export.bundles.wide import (
    Candidate,
    calibration_options,
    held_out_calibration,
    study_features,
    study_parser,
    write_study,
)

MODEL = "mlp5"
DESCRIPTORS = ("size", "fpfh")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = study_parser(__doc__, Path("reports/nested_calibration.json"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--kinds", nargs="+", default=["none", "novelty", "sigmoid"],
                    choices=calibration_options(MODEL))  # fmt: skip
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="where scored groups are kept (default: under data/cache/)")  # fmt: skip
    a = ap.parse_args(argv)
    started = time.perf_counter()
    features, tags, _, labels, groups = study_features(a)
    items = tags["item"].astype(str)
    candidate = Candidate(DESCRIPTORS, MODEL, 0.0)
    key = hashlib.sha256(np.ascontiguousarray(features).tobytes()).hexdigest()[:12]
    checkpoint = a.checkpoint or Path("data/cache/nested_calibration") / f"{key}.json"
    checkpoint.parent.mkdir(parents=True, exist_ok=True)
    scored: dict[str, dict[str, dict[str, float]]] = (
        json.loads(checkpoint.read_text()) if checkpoint.exists() else {}
    )

    def keep(kind: str) -> Any:
        def one(group: str, row: dict[str, float]) -> None:
            scored.setdefault(kind, {})[group] = row
            checkpoint.write_text(json.dumps(scored, indent=1))
            print(f"  {kind:8s} {group:28s} accuracy {row['accuracy']:.3f} ECE {row['ece']:.3f}"
                  f"  ({time.perf_counter() - started:.0f} s)", flush=True)  # fmt: skip

        return one

    for kind in a.kinds:
        held_out_calibration(features, labels, groups, candidate, kind, items, a.workers,
                             scored.get(kind), keep(kind))  # fmt: skip
    complete = {k: scored[k] for k in a.kinds if set(scored.get(k, {})) == set(groups)}
    mean_ece = {k: round(float(np.mean([r["ece"] for r in v.values()])), 4)
                for k, v in complete.items()}  # fmt: skip
    report = {
        "command": "python -m model_export.evaluation.nested_calibration "
        + " ".join(sys.argv[1:] if argv is None else argv),
        "what": f"encoder+{'+'.join(DESCRIPTORS)} {MODEL} (the default bundle's recipe) on the "
        "wide set's features as the default serves them; each group held out, the calibrated "
        "recipe fitted on the rest",
        "configurations": int(len(labels)),
        "groups": sorted(groups),
        "held_out": scored,
        "mean_ece": mean_ece,
        "chosen": min(mean_ece, key=lambda k: mean_ece[k]) if mean_ece else None,
        "seconds": round(time.perf_counter() - started, 1),
    }
    write_study(report, a.out, markdown(report))
    print(json.dumps({"mean_ece": mean_ece, "chosen": report["chosen"]}))
    return report


def markdown(r: dict[str, Any]) -> str:
    rows = []
    for kind, by_group in r["held_out"].items():
        if not by_group:
            continue
        worst_group, worst = max(by_group.items(), key=lambda kv: kv[1]["ece"])
        mean = r["mean_ece"].get(kind)
        mean_text = f"{mean:.3f}" if mean is not None else "not complete"
        accuracy = float(np.mean([v["accuracy"] for v in by_group.values()]))
        rows.append(f"| {kind} | {len(by_group)} of {len(r['groups'])} | {mean_text} | "
                    f"{worst['ece']:.3f} ({worst_group}) | {accuracy:.3f} |")  # fmt: skip
    choice = (f"Chosen by the lowest mean ECE: **{r['chosen']}**." if r["chosen"]
              else "No kind is complete yet: no choice.")  # fmt: skip
    return (
        "# The default bundle's calibration by nested held-out ECE\n\n"
        f"**All data synthetic** (the wide training set, {r['configurations']} captures). Run: "
        f"`{r['command'].strip()}` ({r['seconds']:.0f} s on 2 cores in its last part; a stopped "
        "run resumes from its checkpoint). Each design family or rig held out in turn, the "
        f"calibrated {r['what']}.\n\n"
        "| calibration | groups scored | mean ECE, each group held out | "
        "worst group (of those scored) | mean accuracy |\n|---|---|---|---|---|\n"
        + "\n".join(rows)
        + f"\n\n{choice}\n"
    )


if __name__ == "__main__":
    main()

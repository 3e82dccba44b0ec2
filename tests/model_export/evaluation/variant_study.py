"""What every variant study's report must hold, whichever variants it scores."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def check_variant_report(report: dict[str, Any], names: list[str], shipped: str,
                         out: Path) -> None:  # fmt: skip
    """`names` scored in that order, `shipped` first and the rule's reference, every variant
    on the same held-out groups (at least two) with accuracies in [0, 1], and the report as
    written to `out` (its markdown naming the choice)."""
    assert names[0] == shipped and len(names) == len(set(names))
    assert [r["variant"] for r in report["variants"]] == names
    assert report["rule"]["reference"] == shipped and report["chosen"] in names
    groups = set(report["variants"][0]["held_out"])
    assert len(groups) >= 2
    for r in report["variants"]:
        assert set(r["held_out"]) == groups
        assert all(0.0 <= a <= 1.0 for a in r["held_out"].values())
    assert json.loads(out.read_text()) == report
    assert "Chosen:" in out.with_suffix(".md").read_text()

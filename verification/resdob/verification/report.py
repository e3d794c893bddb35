"""The verification report: one record per check, written as JSON and as markdown."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from resdob.core import json_dumps, to_jsonable


@dataclass(frozen=True)
class CheckRecord:
    """One check of the report.

    Attributes:
        check: Family (``dob-bound``, ``cbf-validity``, ``invariance``).
        name: What was checked, e.g. ``point / static circle``.
        passed: Whether the outcome is the expected one.
        result: Short outcome, e.g. ``certified``, ``uncertified (expected)``, ``no exit in 60 cases``.
        expected: The outcome the check asserts.
        assumptions: What the result depends on, in words.
        solver: Solver(s) used.
        certificate_degree: SOS degrees (``None`` when not an SOS check).
        time_s: Wall time of the check.
        details: Numbers for the tables (free-form, JSON-ready).
    """

    check: str
    name: str
    passed: bool
    result: str
    expected: str
    assumptions: tuple[str, ...]
    solver: str
    certificate_degree: dict[str, int] | None
    time_s: float
    details: dict[str, Any] = field(default_factory=dict)


@dataclass
class Report:
    """Collects :class:`CheckRecord` s and writes them."""

    title: str = "resdob verification report"
    records: list[CheckRecord] = field(default_factory=list)
    meta: dict[str, Any] = field(default_factory=dict)

    def add(self, record: CheckRecord) -> None:
        """Append one record."""
        self.records.append(record)

    @property
    def passed(self) -> bool:
        """True when every check passed."""
        return all(r.passed for r in self.records)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return to_jsonable(
            {
                "title": self.title,
                "passed": self.passed,
                "meta": self.meta,
                "checks": [asdict(r) for r in self.records],
            }
        )

    def to_markdown(self) -> str:
        """Human-readable report with a summary table and per-check tables."""
        lines = [f"# {self.title}", ""]
        for k, v in self.meta.items():
            lines.append(f"- **{k}**: {v}")
        lines += ["", "## Summary", "", "| check | name | expected | result | pass | solver | degree | time (s) |"]
        lines.append("|---|---|---|---|---|---|---|---|")
        for r in self.records:
            deg = "" if r.certificate_degree is None else ", ".join(f"{k} {v}" for k, v in r.certificate_degree.items())
            lines.append(
                f"| {r.check} | {r.name} | {r.expected} | {r.result} | {'yes' if r.passed else '**NO**'} "
                f"| {r.solver} | {deg} | {r.time_s:.2f} |"
            )
        for r in self.records:
            lines += ["", f"## {r.check}: {r.name}", "", f"Result: **{r.result}** (expected: {r.expected}).", ""]
            if r.assumptions:
                lines.append("Assumptions:")
                lines += [f"- {a}" for a in r.assumptions]
                lines.append("")
            table = r.details.get("table")
            if table:
                cols = list(table[0].keys())
                lines.append("| " + " | ".join(cols) + " |")
                lines.append("|" + "---|" * len(cols))
                for row in table:
                    lines.append("| " + " | ".join(_fmt(row[c]) for c in cols) + " |")
                lines.append("")
            for k, v in r.details.items():
                if k != "table":
                    lines.append(f"- {k}: {_fmt(v)}")
        return "\n".join(lines) + "\n"

    def write(self, directory: Path) -> tuple[Path, Path]:
        """Write ``report.json`` and ``report.md`` into ``directory``; returns both paths."""
        directory.mkdir(parents=True, exist_ok=True)
        pj, pm = directory / "report.json", directory / "report.md"
        pj.write_text(json_dumps(self.to_dict(), indent=1, sort_keys=False))
        pm.write_text(self.to_markdown())
        return pj, pm


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.4g}"
    return str(v)

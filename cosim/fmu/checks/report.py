"""A validation report: one PASS, FAIL or SKIP line per check."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

PASS, FAIL, SKIP = "PASS", "FAIL", "SKIP"


@dataclass
class Check:
    name: str
    status: str
    detail: str = ""


@dataclass
class Report:
    fmu: Path
    checks: list[Check] = field(default_factory=list)

    def add(self, name: str, ok: bool | None, detail: str = "") -> None:
        self.checks.append(Check(name, SKIP if ok is None else PASS if ok else FAIL, detail))

    @property
    def failed(self) -> list[Check]:
        return [c for c in self.checks if c.status == FAIL]

    def text(self) -> str:
        lines = [f"{self.fmu}:"]
        for c in self.checks:
            lines.append(f"  {c.status}  {c.name}" + (f": {c.detail}" if c.detail else ""))
        n = {s: sum(c.status == s for c in self.checks) for s in (PASS, FAIL, SKIP)}
        lines.append(f"  -> {n[PASS]} passed, {n[FAIL]} failed, {n[SKIP]} skipped")
        return "\n".join(lines)

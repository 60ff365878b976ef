"""The modal-analysis plan of Appendix A-VI: a ``*.txt`` of (frequency [Hz], amplitude [mm]).

One mode per line, two numbers separated by blanks, a tab, a comma or a semicolon;
``#`` starts a comment; blank lines are ignored.  :func:`check_plan` validates every line
before anything moves and names the line and the limit each broken rule is about.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from hydromodal.config import RigConfig
from hydromodal.config.limits import SQRT3, sine_problems
from hydromodal.errors import InputError

MAX_PLAN_BYTES = 1_000_000
MAX_MODES = 1000
_SPLIT = re.compile(r"[\s,;]+")


@dataclass(frozen=True)
class Dwell:
    """One row of a plan: a sine dwell at one frequency and amplitude, SI units.

    (Called ``Mode`` before, as the thesis's Appendix A-VI does; ``Mode`` stays as an
    alias, and the JSON/HDF5 names keep "mode": model-notes §38.4.)"""

    index: int  #: 1-based
    line: int  #: line in the file
    frequency_hz: float
    amplitude_m: float

    @property
    def acceleration_m_s2(self) -> float:
        """Peak acceleration ``w^2 A`` (eq. 2.17)."""
        return (2 * math.pi * self.frequency_hz) ** 2 * self.amplitude_m

    @property
    def sp_m_s(self) -> float:
        """Peak speed ``w A`` (eq. 2.18)."""
        return 2 * math.pi * self.frequency_hz * self.amplitude_m

    @property
    def spc_m_s(self) -> float:
        """Critical speed ``sqrt(3) Sp`` (eq. 2.19)."""
        return SQRT3 * self.sp_m_s

    def to_json(self) -> dict:
        """Thesis units."""
        return {"mode": self.index, "line": self.line, "frequency_hz": self.frequency_hz,
                "amplitude_mm": self.amplitude_m * 1e3,
                "acceleration_m_s2": self.acceleration_m_s2, "sp_mm_s": self.sp_m_s * 1e3,
                "spc_mm_s": self.spc_m_s * 1e3}


#: the old name of :class:`Dwell`
Mode = Dwell


@dataclass
class Plan:
    """A validated plan."""

    source: str
    text: str
    dwells: list[Dwell] = field(default_factory=list)  #: the dwells (the file's rows)

    @property
    def modes(self) -> list[Dwell]:
        """The old name of :attr:`dwells` (the file format and JSON keep "mode")."""
        return self.dwells


@dataclass(frozen=True)
class PlanProblem:
    """One broken rule."""

    line: int
    message: str

    def __str__(self) -> str:
        return f"line {self.line}: {self.message}"


class PlanError(InputError):
    """A plan that must not run; carries every problem found."""

    def __init__(self, source: str, problems: list[PlanProblem]):
        self.source = source
        self.problems = problems
        shown = "\n  ".join(f"{source}:{p}" for p in problems[:50])
        more = f"\n  ... and {len(problems) - 50} more" if len(problems) > 50 else ""
        super().__init__(f"{source}: {len(problems)} problem(s), nothing was run\n  {shown}{more}")


#: smallest plan amplitude [mm]: about the LVDT's resolution through a 16-bit input
MIN_AMPLITUDE_MM = 0.01


def _number(text: str) -> float:
    """A plain ASCII decimal number (``float`` would also read ``1_0`` as 10 and other
    scripts' digits)."""
    if "_" in text or not text.isascii():
        raise ValueError(text)
    return float(text)


def parse_plan(text: str, cfg: RigConfig, source: str = "plan") -> Plan:
    """Parse and validate plan text; raise :class:`PlanError` listing every problem."""
    problems: list[PlanProblem] = []
    text = text.removeprefix("\ufeff")  # "UTF-8 with BOM" (Excel, Notepad)
    if len(text.encode("utf-8", "replace")) > MAX_PLAN_BYTES:
        raise PlanError(source, [PlanProblem(0, f"file larger than {MAX_PLAN_BYTES} bytes")])
    modes: list[Dwell] = []
    for ln, raw in enumerate(text.splitlines(), 1):
        body = raw.split("#", 1)[0].strip()
        if not body:
            continue
        parts = [p for p in _SPLIT.split(body) if p]
        if len(parts) != 2:
            problems.append(PlanProblem(ln, f"expected two numbers (frequency Hz, amplitude mm), "
                                            f"found {len(parts)} field(s): {body!r}"))
            continue
        try:
            f, a_mm = _number(parts[0]), _number(parts[1])
        except ValueError:
            problems.append(PlanProblem(ln, f"not two numbers: {body!r}"))
            continue
        if not (math.isfinite(f) and math.isfinite(a_mm)):
            problems.append(PlanProblem(ln, f"NaN or infinite value: {body!r}"))
            continue
        bad = False
        if f <= 0:
            problems.append(PlanProblem(ln, f"frequency {f:g} Hz must be > 0"))
            bad = True
        if a_mm <= 0:
            problems.append(PlanProblem(ln, f"amplitude {a_mm:g} mm must be > 0"))
            bad = True
        elif a_mm < MIN_AMPLITUDE_MM:
            problems.append(PlanProblem(ln, f"amplitude {a_mm:g} mm below {MIN_AMPLITUDE_MM:g} "
                                            "mm (under the LVDT's resolution: nothing to "
                                            "compensate or measure)"))
            bad = True
        if bad:
            continue
        a = a_mm * 1e-3
        mode = Dwell(len(modes) + 1, ln, f, a)
        for msg in sine_problems(cfg, f, a):
            problems.append(PlanProblem(ln, msg))
        modes.append(mode)
    if not modes and not problems:
        problems.append(PlanProblem(0, "the plan holds no mode (empty or only comments)"))
    if len(modes) > MAX_MODES:
        problems.append(PlanProblem(0, f"{len(modes)} modes: at most {MAX_MODES}"))
    if problems:
        raise PlanError(source, problems)
    return Plan(source, text, modes)


def load_plan(path: str | Path, cfg: RigConfig) -> Plan:
    """Read and validate a plan file."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_PLAN_BYTES:
            raise PlanError(str(p), [PlanProblem(0, f"file of {size} bytes is larger than "
                                                    f"{MAX_PLAN_BYTES} bytes")])
        text = p.read_bytes().decode("utf-8-sig")  # Excel/Notepad write a BOM
    except UnicodeDecodeError:
        raise PlanError(str(p), [PlanProblem(
            0, "not a UTF-8 text file (save it as UTF-8; UTF-16 is not read)")]) from None
    except OSError as exc:
        raise InputError(f"{p}: cannot read plan ({exc.strerror})") from None
    return parse_plan(text, cfg, str(p))


def default_plan_path() -> Path:
    """The plan built from Table 2.3 that ships with the package."""
    from importlib.resources import files

    return Path(str(files("hydromodal") / "data" / "plan-table-2-3.txt"))


def plan_from_table(rows: list[tuple[float, float]], header: str = "") -> str:
    """Plan text from (frequency Hz, amplitude mm) rows."""
    lines = [f"# {h}" for h in header.splitlines()] if header else []
    lines.append("# frequency_hz  amplitude_mm")
    lines += [f"{f:g}\t{a:.6g}" for f, a in rows]
    return "\n".join(lines) + "\n"

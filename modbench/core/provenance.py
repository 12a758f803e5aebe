"""What every run records about where it ran: package and simulator versions, git commit, machine."""

from __future__ import annotations

import importlib.metadata
import os
import platform
import subprocess
from pathlib import Path
from typing import Any

PACKAGES = (
    "modbench", "numpy", "torch", "gymnasium", "gymnasium-robotics", "mujoco",
    "metaworld", "robosuite", "stable-baselines3", "safetensors", "pandas",
)  # fmt: skip


#: modbench's own version (pyproject.toml's; the package root re-exports it as ``__version__``)
VERSION = "0.1.0"


def package_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit(repo: Path | None = None) -> dict[str, Any]:
    """The checkout's commit and whether it had uncommitted changes (None outside a git checkout)."""
    where = repo or Path(__file__).resolve().parents[2]

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(where), *args], capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()

    try:
        return {
            "commit": git("rev-parse", "HEAD"),
            "dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
        }
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def _first_processor() -> dict[str, str]:
    """The first processor's fields in /proc/cpuinfo (Linux; {} elsewhere)."""
    fields: dict[str, str] = {}
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            key, _, value = line.partition(":")
            fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    return fields


def cpu_model() -> str | None:
    """The processor's model name (Linux: /proc/cpuinfo): floats, and so curves, can differ
    between CPU models even with the same code, seed and packages."""
    return _first_processor().get("model name") or platform.processor() or None


def cpu_identity() -> str | None:
    """The processor's vendor, family, model and stepping, and the instruction set torch's CPU
    kernels use: one model name ("AMD EPYC") covers several processor generations, and math
    libraries pick their code path by processor (MKL does), so the name alone cannot say that two
    runs summed their floats the same way."""
    fields = _first_processor()
    if not all(fields.get(k) for k in ("vendor_id", "cpu family", "model", "stepping")):
        return None
    import torch

    return (
        f"{fields['vendor_id']} family {fields['cpu family']} model {fields['model']} "
        f"stepping {fields['stepping']}, torch kernels {torch.backends.cpu.get_cpu_capability()}"
    )


def cpu_label(provenance: dict[str, Any]) -> str:
    """A run's CPU as a report names it: its model name, and its identity where it was recorded."""
    name = str(provenance.get("cpu") or "unknown CPU")
    return f"{name} ({provenance['cpu_id']})" if provenance.get("cpu_id") else name


def short_commit(provenance: dict[str, Any]) -> str:
    """The seven-character commit a run's provenance records ("": none recorded)."""
    git = provenance.get("git")
    return str(git.get("commit") or "")[:7] if isinstance(git, dict) else ""


def same_cpu(a: dict[str, Any], b: dict[str, Any]) -> bool | None:
    """Whether two runs' provenances name the same processor: None where their model names agree
    but one of them did not record its identity (``cpu_identity``), so it cannot be told."""
    if a.get("cpu") != b.get("cpu"):
        return False
    if not a.get("cpu_id") or not b.get("cpu_id"):
        return None
    return bool(a["cpu_id"] == b["cpu_id"])


def provenance() -> dict[str, Any]:
    import torch

    return {
        "packages": package_versions(),
        "git": git_commit(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "cpu": cpu_model(),
        "cpu_id": cpu_identity(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
    }

"""What produced a result: code version, profile hash, model hash, seed, backend."""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

from .. import __version__


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """The package version, plus the git commit (and '+dirty') when running from a checkout."""
    root = Path(__file__).resolve().parents[2]  # flickctl/support/provenance.py -> the checkout
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=12"],
            capture_output=True, text=True, timeout=2,
        )
        if out.returncode == 0 and out.stdout.strip():
            return f"{__version__}+g{out.stdout.strip()}"
    except (OSError, subprocess.SubprocessError):
        pass
    return __version__


def provenance(*, profile_hash: str, seed: int | None = None, model_hash: str | None = None,
               backend: str | None = None) -> dict:
    return {
        "code_version": code_version(),
        "profile_hash": profile_hash,
        "model_hash": model_hash,
        "seed": seed,
        "backend": backend,
    }

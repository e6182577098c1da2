"""numba's on-disk cache, kept true to the sources: a cached function is checked only against
its own file, so one that inlines a function from another file would run that file's old
code after it changed; any change to the package's sources clears the package's caches, and
so does another MuJoCo release (the compiled code holds its ``mjtState`` bits as constants
and calls its library)."""

from __future__ import annotations

import contextlib
import hashlib
from importlib import metadata
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
STAMP = PACKAGE / "__pycache__" / "numba-sources.sha256"
# Written once a run has compiled the laws against the sources STAMP names (its digest).
COMPILED = PACKAGE / "__pycache__" / "numba-compiled.sha256"


def sources_digest(root: Path = PACKAGE) -> str:
    h = hashlib.sha256()
    for dist in ("mujoco", "mujoco-core", "numba"):
        with contextlib.suppress(metadata.PackageNotFoundError):
            h.update(f"{dist}=={metadata.version(dist)}\n".encode())
    for path in sorted(root.rglob("*.py")):
        if "__pycache__" not in path.parts:
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def refresh(root: Path = PACKAGE, stamp: Path = STAMP) -> bool:
    """Remove the package's numba cache files if the sources changed since they were made;
    True if it did. Silent where the package cannot be written (an installed copy's sources
    change only when it is reinstalled, which gives every file a new time stamp anyway)."""
    digest = sources_digest(root)
    try:
        if stamp.read_text(encoding="ascii") == digest:
            return False
    except (OSError, UnicodeDecodeError):
        pass
    with contextlib.suppress(OSError):
        for cached in (*root.rglob("*.nbi"), *root.rglob("*.nbc")):
            with contextlib.suppress(FileNotFoundError):
                cached.unlink()
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_name(stamp.name + ".partial")
        tmp.write_text(digest, encoding="ascii")
        tmp.replace(stamp)
    return True


def compiled(stamp: Path | None = None, marker: Path | None = None) -> bool:
    """Whether the laws were compiled since the sources (or MuJoCo, or numba) last changed."""
    stamp, marker = stamp or STAMP, marker or COMPILED
    try:
        return marker.read_text(encoding="ascii") == stamp.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError):
        return False


def mark_compiled(stamp: Path | None = None, marker: Path | None = None) -> None:
    """Record that the laws are compiled (silent where the package cannot be written)."""
    stamp, marker = stamp or STAMP, marker or COMPILED
    with contextlib.suppress(OSError, UnicodeDecodeError):
        tmp = marker.with_name(marker.name + ".partial")
        tmp.write_text(stamp.read_text(encoding="ascii"), encoding="ascii")
        tmp.replace(marker)

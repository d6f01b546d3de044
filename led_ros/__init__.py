"""led_ros: learning by experience and demonstration (Pagliuca & Nolfi 2015) on ROS 2."""

from __future__ import annotations

import hashlib
import os
import platform
import sys
from pathlib import Path

__version__ = "0.1.0"


def compiled_sources() -> list[Path]:
    """The modules where compiled functions may live: the core, the shared world and engine
    pieces, and every task folder."""
    package = Path(__file__).parent
    folders = ("core", "worlds", "engines", "tasks")
    return sorted(path for folder in folders for path in (package / folder).rglob("*.py"))


# The numba settings this package chose (not the user): ``led_ros.bench --compare`` starts another
# revision's tree without them, so that tree chooses its own.
NUMBA_ENVIRONMENT_SET: set[str] = set()


def _set_numba_option(name: str, value: str, config_name: str) -> None:
    os.environ[name] = value
    NUMBA_ENVIRONMENT_SET.add(name)
    if "numba" in sys.modules:  # numba read its config already: tell it directly
        setattr(sys.modules["numba"].config, config_name, value)


def _key_numba_cache_by_source() -> None:
    """Point numba's on-disk cache at a directory named by a hash of the compiled code's sources.

    numba revalidates a cached kernel by the timestamp of the file that defines it, not of the
    modules whose compiled functions it inlines (the world rules), so editing a world module could
    silently run stale machine code.  A directory per hash of ``compiled_sources()`` makes that
    impossible.  A NUMBA_CACHE_DIR set by the user wins.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    digest = hashlib.sha256()
    for path in compiled_sources():
        digest.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    _set_numba_option("NUMBA_CACHE_DIR", str(base / "led_ros" / "numba" / digest.hexdigest()[:16]), "CACHE_DIR")


def _compile_without_gathers() -> None:
    """Compile for this CPU with LLVM's ``prefer-no-gather`` tuning: table lookups in the lane
    loops as scalar loads, not vector gathers.

    On x86-64 processors with the microcode mitigation of Gather Data Sampling (Intel, 2023), a
    gather costs many times the loads it replaces.  On the development machine (an Ice Lake Xeon
    VM) the lanes' logistic took 8.7 ns an element with gathers and 2.3 ns without, and the fast
    engines ran 1.15x to 1.31x faster (``led-ros bench --compare``; README, "The command line").
    The machine code differs, its arithmetic does not: the same loads, the same bits.  A
    NUMBA_CPU_FEATURES set by the user wins, and so does NUMBA_ENABLE_AVX=0.
    """
    if os.environ.get("NUMBA_CPU_FEATURES") is not None or os.environ.get("NUMBA_ENABLE_AVX") == "0":
        return
    features = host_features_without_gathers()
    if features is not None:
        _set_numba_option("NUMBA_CPU_FEATURES", features, "CPU_FEATURES")


def host_features_without_gathers() -> str | None:
    """This host's LLVM CPU features with ``+prefer-no-gather`` added, or None where the tuning does
    not apply: not x86-64, no AVX2 (so no gathers), or an LLVM before 17 (which warns about the
    feature and ignores it)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    import llvmlite.binding as llvm

    if llvm.llvm_version_info < (17,):
        return None
    try:
        features = llvm.get_host_cpu_features().flatten()
    except RuntimeError:  # LLVM cannot tell this host's features: leave numba's own choice
        return None
    return f"{features},+prefer-no-gather" if "+avx2" in features.split(",") else None


_key_numba_cache_by_source()
_compile_without_gathers()

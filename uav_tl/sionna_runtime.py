"""Point Dr.Jit's LLVM backend at a libLLVM it can use, before mitsuba/drjit are imported.

Dr.Jit 1.5 (Sionna RT 2.2's JIT) aborts the process with LLVM 15 ("LLVM ERROR: Cannot select:
... fminimum"), Debian 12's default; LLVM >= 17 works. Dr.Jit reads ``DRJIT_LIBLLVM_PATH`` once,
when it is imported, so :func:`configure_llvm` must run first. Nothing here imports drjit.
"""

from __future__ import annotations

import glob
import importlib.util
import os
import re
import shutil
import subprocess
import sys
from typing import Optional

ENV_VAR = "DRJIT_LIBLLVM_PATH"
MIN_VERSION = 17
VERSIONS = (21, 20, 19, 18, 17)  # newest first
DPKG_PACKAGES = tuple(f"libllvm{v}" for v in VERSIONS)
SEARCH_GLOBS = (
    tuple(
        pattern.format(arch=arch, v=v)
        for v in VERSIONS
        for arch in ("x86_64-linux-gnu", "aarch64-linux-gnu")
        for pattern in (
            "/usr/lib/{arch}/libLLVM.so.{v}*",
            "/usr/lib/{arch}/libLLVM-{v}.so*",
            "/usr/lib/llvm-{v}/lib/libLLVM.so*",
            "/usr/lib/llvm-{v}/lib/libLLVM-{v}.so*",
        )
    )
    + tuple(f"/usr/lib64/libLLVM.so.{v}*" for v in VERSIONS)
    + tuple(f"/usr/lib64/libLLVM-{v}.so*" for v in VERSIONS)
)

FIX = (
    f"install LLVM >= {MIN_VERSION} with `apt-get install libllvm19` (Debian/Ubuntu) "
    f"or set {ENV_VAR} to a libLLVM.so of version >= {MIN_VERSION}"
)


class RayTracerUnavailable(RuntimeError):
    """Sionna RT cannot run here (not installed, or no usable libLLVM for Dr.Jit)."""


def llvm_version(path: str) -> Optional[int]:
    """Major LLVM version read from a library's (resolved) file name, or None if it does not say."""
    for name in (os.path.basename(os.path.realpath(path)), os.path.basename(path), path):
        m = re.search(r"libLLVM(?:-(\d+)|\.so\.(\d+))", name) or re.search(r"llvm-(\d+)", name)
        if m:
            return int(next(g for g in m.groups() if g))
    return None


def _dpkg_candidates() -> list[str]:
    if not DPKG_PACKAGES or shutil.which("dpkg") is None:
        return []
    found = []
    for pkg in DPKG_PACKAGES:
        try:
            out = subprocess.run(["dpkg", "-L", pkg], capture_output=True, text=True, timeout=10).stdout
        except (OSError, subprocess.SubprocessError):
            continue
        found += [line.strip() for line in out.splitlines() if re.search(r"/libLLVM[^/]*\.so[^/]*$", line.strip())]
    return found


def find_libllvm() -> Optional[str]:
    """The newest libLLVM >= 17 found by ``dpkg -L libllvmNN`` or in the usual library paths."""
    for path in _dpkg_candidates() + [p for g in SEARCH_GLOBS for p in sorted(glob.glob(g))]:
        if os.path.isfile(path) and (llvm_version(path) or 0) >= MIN_VERSION:
            return path
    return None


def _loaded_libllvm() -> Optional[str]:
    """The libLLVM mapped into this process (Linux), if any."""
    try:
        with open("/proc/self/maps") as fh:
            for line in fh:
                if "libLLVM" in line:
                    return line.split()[-1]
    except OSError:
        pass
    return None


def configure_llvm() -> str:
    """Set ``DRJIT_LIBLLVM_PATH`` to a libLLVM >= 17 and return it; raise :class:`RayTracerUnavailable`.

    A user-set value is kept when it names an existing file (unless its name shows a version
    below 17, which would crash the process). If drjit is already imported the choice was made
    at its import: the library it loaded is checked instead.
    """
    if "drjit" in sys.modules:
        loaded = _loaded_libllvm() or os.environ.get(ENV_VAR, "")
        version = llvm_version(loaded) if loaded else None
        if version is not None and version < MIN_VERSION:
            raise RayTracerUnavailable(
                f"drjit was imported with LLVM {version} ({loaded}), which crashes it; "
                f"call configure_llvm() before importing drjit/mitsuba, and {FIX}"
            )
        return loaded or "libLLVM chosen when drjit was imported (not visible here)"
    user = os.environ.get(ENV_VAR)
    if user and os.path.isfile(user):
        version = llvm_version(user)
        if version is not None and version < MIN_VERSION:
            raise RayTracerUnavailable(f"{ENV_VAR}={user} is LLVM {version}, which crashes Dr.Jit; {FIX}")
        return user
    path = find_libllvm()
    if path is None:
        where = f" ({ENV_VAR}={user} does not exist)" if user else ""
        raise RayTracerUnavailable(f"no libLLVM >= {MIN_VERSION} found for Dr.Jit{where}: {FIX}")
    os.environ[ENV_VAR] = path
    return path


def _installed(module: str) -> bool:
    """Whether a top-level module can be found, without importing it (sionna's __init__ imports drjit)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def raytracer_available() -> tuple[bool, str]:
    """(True, libLLVM path) if Sionna RT can run here, else (False, the reason in one line).

    Checks that sionna-rt, mitsuba and drjit are installed (without importing them) and that
    a usable libLLVM is configured; never imports drjit before that succeeded.
    """
    for module, dist in (("sionna", "sionna-rt"), ("mitsuba", "mitsuba"), ("drjit", "drjit")):
        if not _installed(module):
            return False, f"{dist} is not installed: pip install sionna-rt==2.2.0"
    roots = importlib.util.find_spec("sionna").submodule_search_locations or ()
    if not any(os.path.isdir(os.path.join(d, "rt")) for d in roots):
        return False, "sionna-rt is not installed (found sionna without sionna.rt): pip install sionna-rt==2.2.0"
    try:
        return True, configure_llvm()
    except RayTracerUnavailable as err:
        return False, str(err)


def import_sionna():
    """(sionna.rt, mitsuba, drjit), imported after pointing Dr.Jit at a usable libLLVM."""
    configure_llvm()
    import drjit as dr
    import mitsuba as mi
    import sionna.rt as rt

    return rt, mi, dr

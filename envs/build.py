"""Build the project's FMUs from their C sources.

Each model under ``envs/fmus/<ModelIdentifier>/`` is the source of an FMI 2.0
co-simulation FMU: ``modelDescription.xml`` and the model's C files, plus the FMI layer,
integrator and shared physics in ``envs/fmus/common/``. Building compiles them with the
machine's C compiler into a shared library and zips it with the sources into
``<cache>/<ModelIdentifier>.fmu``, a binary FMU that still carries its sources.

The cache is ``$PUMPTURBINE_FMU_CACHE`` when set, else ``$XDG_CACHE_HOME/pumpturbine-drl``
(``~/.cache/pumpturbine-drl``). A build is redone whenever the sources or the compiler
command change, so ``fmu_path()`` always returns an up-to-date FMU.

Command line (prints where each built FMU lies)::

    python -m envs.build              # build what is missing or out of date
    python -m envs.build --force      # rebuild everything
    python -m envs.build BlowOut      # one model
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import fmpy

MODELS_DIR = Path(__file__).parent / "fmus"
COMMON_DIR = MODELS_DIR / "common"
FMI_HEADERS_DIR = Path(fmpy.__file__).parent / "c-code"
CFLAGS = ["-O2", "-std=c99", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra"]


class FMUBuildError(RuntimeError):
    """The FMU could not be built (no compiler, or the compiler failed)."""


def available_models() -> list[str]:
    return sorted(p.name for p in MODELS_DIR.iterdir() if (p / "modelDescription.xml").is_file())


def cache_dir() -> Path:
    if os.environ.get("PUMPTURBINE_FMU_CACHE"):
        return Path(os.environ["PUMPTURBINE_FMU_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "pumpturbine-drl"


def find_compiler() -> str:
    """The C compiler: ``$CC`` if set, else the first of cc, gcc, clang on the PATH."""
    candidates = [os.environ["CC"]] if os.environ.get("CC") else ["cc", "gcc", "clang"]
    for name in candidates:
        path = shutil.which(name)
        if path:
            return path
    raise FMUBuildError(
        "No C compiler found (looked for "
        + ", ".join(candidates)
        + "). The FMUs are built from C source on first use. Install one, e.g. "
        "'sudo apt install gcc' (Debian/Ubuntu), 'sudo dnf install gcc' (Fedora) or "
        "'xcode-select --install' (macOS), or point $CC at a compiler."
    )


def _source_files(model: str) -> list[Path]:
    model_dir = MODELS_DIR / model
    return sorted(model_dir.glob("*.[ch]")) + sorted(COMMON_DIR.glob("*.[ch]"))


def _digest(model: str, command: list[str]) -> str:
    h = hashlib.sha256()
    for path in [MODELS_DIR / model / "modelDescription.xml", *_source_files(model)]:
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    h.update(" ".join(command).encode())
    h.update(fmpy.platform.encode())
    return h.hexdigest()


@contextlib.contextmanager
def _exclusive(lock_path: Path):
    """Serialize builds of one model across processes (parallel test workers, vector envs)."""
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "w") as lock:
        try:
            import fcntl
        except ImportError:  # Windows: builds are atomic renames, races only waste work
            yield
            return
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _compile(model: str, compiler: str, target: Path) -> None:
    model_dir = MODELS_DIR / model
    with tempfile.TemporaryDirectory(prefix=f"{model}-build-") as tmp:
        staging = Path(tmp) / model
        sources = staging / "sources"
        sources.mkdir(parents=True)
        shutil.copy2(model_dir / "modelDescription.xml", staging)
        for path in _source_files(model):
            shutil.copy2(path, sources)
        binary_dir = staging / "binaries" / fmpy.platform
        binary_dir.mkdir(parents=True)
        library = binary_dir / (model + fmpy.sharedLibraryExtension)
        command = [compiler, *CFLAGS, f"-I{sources}", f"-I{FMI_HEADERS_DIR}",
                   *map(str, sorted(sources.glob("*.c"))), "-o", str(library), "-lm"]
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise FMUBuildError(
                f"Compiling the {model} FMU failed ({' '.join(command)}):\n{result.stderr}"
            )
        partial = target.with_suffix(f".fmu.{os.getpid()}.tmp")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(staging.rglob("*")):
                if path.is_file():
                    archive.write(path, path.relative_to(staging).as_posix())
        os.replace(partial, target)


def fmu_path(model: str, force: bool = False) -> Path:
    """Path of the built FMU of ``model`` (e.g. ``"BlowOut"``), building it if needed."""
    if model not in available_models():
        raise ValueError(f"No FMU source named {model!r}; available: {', '.join(available_models())}")
    compiler = find_compiler()
    digest = _digest(model, [compiler, *CFLAGS])
    target = cache_dir() / f"{model}.fmu"
    stamp = target.with_suffix(".fmu.sha256")
    with _exclusive(target.with_suffix(".fmu.lock")):
        if force or not target.is_file() or not stamp.is_file() or stamp.read_text() != digest:
            _compile(model, compiler, target)
            stamp.write_text(digest)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m envs.build", description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", help=f"models to build (default: all of {', '.join(available_models())})")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    args = parser.parse_args(argv)
    try:
        for model in args.models or available_models():
            print(fmu_path(model, force=args.force))
    except (FMUBuildError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

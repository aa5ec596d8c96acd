"""Build the project's FMUs from their C sources.

Each model under ``envs/fmus/<ModelIdentifier>/`` is the source of an FMI 2.0
co-simulation FMU: ``modelDescription.xml`` and the model's C files, plus the FMI layer,
integrator and shared physics in ``envs/fmus/common/``. Building compiles them with the
machine's C compiler into a shared library and zips it with the sources into
``<cache>/<ModelIdentifier>.fmu``, a binary FMU that still carries its sources.

The same sources also build an FMI 3.0 FMU, ``<cache>/<ModelIdentifier>-fmi3.fmu``: the
FMI 3.0 layer (``fmi3_cosimulation.c``) replaces the FMI 2.0 one, and its
``modelDescription.xml`` and ``sources/buildDescription.xml`` are generated from the
FMI 2.0 model description, which stays the one description of each model.

The cache is ``$PUMPTURBINE_FMU_CACHE`` when set, else ``$XDG_CACHE_HOME/pumpturbine-drl``
(``~/.cache/pumpturbine-drl``). A build is redone whenever the sources or the compiler
command change, so ``fmu_path()`` always returns an up-to-date FMU.

Command line (prints where each built FMU lies)::

    python -m envs.build              # build what is missing or out of date
    python -m envs.build --force      # rebuild everything
    python -m envs.build BlowOut      # one model
    python -m envs.build --fmi-version 3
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
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy

MODELS_DIR = Path(__file__).parent / "fmus"
COMMON_DIR = MODELS_DIR / "common"
FMI_HEADERS_DIR = Path(fmpy.__file__).parent / "c-code"
CFLAGS = ["-O2", "-std=c99", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra"]
#: the FMI layer of each FMI version; a build compiles its own and leaves the others out, with
#: the other C files the model's <SourceFiles> names (the layers' shared core fmu_core.c too)
FMI_LAYERS = {2: "fmi2_cosimulation.c", 3: "fmi3_cosimulation.c"}


class FMUBuildError(RuntimeError):
    """The FMU could not be built (no compiler, or the compiler failed)."""


def available_models(models_dir: Path | None = None) -> list[str]:
    return sorted(p.name for p in (models_dir or MODELS_DIR).iterdir() if (p / "modelDescription.xml").is_file())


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


def _source_files(model_dir: Path, fmi_version: int) -> list[Path]:
    """The headers of the model and of common/, and the C files its description's <SourceFiles> names (with the FMI
    layer of `fmi_version`), from either folder."""
    listed = ET.parse(model_dir / "modelDescription.xml").findall("CoSimulation/SourceFiles/File")
    compiled = {FMI_LAYERS[fmi_version] if file.get("name") == FMI_LAYERS[2] else file.get("name") for file in listed}
    return [
        path
        for path in sorted(model_dir.glob("*.[ch]")) + sorted(COMMON_DIR.glob("*.[ch]"))
        if path.suffix == ".h" or path.name in compiled
    ]


# ------------------------------------------------------------------ FMI 3.0 descriptions

# FMI 2.0 attribute -> its FMI 3.0 name, or None where FMI 3.0 has no such attribute
_FMI3_ROOT_ATTRIBUTES = {"fmiVersion": None, "guid": "instantiationToken", "numberOfEventIndicators": None}
_FMI3_COSIMULATION_ATTRIBUTES = {
    "canGetAndSetFMUstate": "canGetAndSetFMUState",
    "canSerializeFMUstate": "canSerializeFMUState",
    "providesDirectionalDerivative": "providesDirectionalDerivatives",
    "canNotUseMemoryManagementFunctions": None,
    "canInterpolateInputs": None,
    "canRunAsynchronuously": None,
}
# ModelStructure: FMI 2.0 list -> FMI 3.0 element per unknown
_FMI3_UNKNOWNS = {"Outputs": "Output", "Derivatives": "ContinuousStateDerivative", "InitialUnknowns": "InitialUnknown"}
# elements that read the same in both versions
_FMI3_UNCHANGED = {"UnitDefinitions", "LogCategories", "DefaultExperiment", "VendorAnnotations"}


def _renamed(attributes: dict[str, str], names: dict[str, str | None]) -> dict[str, str]:
    return {names.get(key, key): value for key, value in attributes.items() if names.get(key, key) is not None}


def fmi3_descriptions(fmi2_model_description: bytes) -> tuple[bytes, bytes]:
    """The FMI 3.0 ``modelDescription.xml`` and ``sources/buildDescription.xml`` of a
    co-simulation FMU with Real variables only, from its FMI 2.0 model description."""
    fmi2 = ET.fromstring(fmi2_model_description)
    if fmi2.find("CoSimulation") is None:
        raise FMUBuildError("the FMI 3.0 layer needs a <CoSimulation> model description")
    variables = fmi2.findall("ModelVariables/ScalarVariable")
    # FMI 2.0 refers to variables by 1-based index, FMI 3.0 by value reference
    reference = {str(i): v.get("valueReference") for i, v in enumerate(variables, start=1)}

    root = ET.Element("fmiModelDescription", {"fmiVersion": "3.0", **_renamed(fmi2.attrib, _FMI3_ROOT_ATTRIBUTES)})
    for element in fmi2:
        if element.tag == "CoSimulation":
            ET.SubElement(root, "CoSimulation", _renamed(element.attrib, _FMI3_COSIMULATION_ATTRIBUTES))
        elif element.tag in _FMI3_UNCHANGED:
            root.append(element)
        elif element.tag == "ModelVariables":
            model_variables = ET.SubElement(root, "ModelVariables")
            for variable in variables:
                real = variable.find("Real")
                if real is None or len(variable) != 1:
                    raise FMUBuildError(f"variable {variable.get('name')!r}: only Real variables are converted to FMI 3.0")
                attributes = {**variable.attrib, **real.attrib}
                if "derivative" in attributes:
                    attributes["derivative"] = reference[attributes["derivative"]]
                ET.SubElement(model_variables, "Float64", attributes)
        elif element.tag == "ModelStructure":
            structure = ET.SubElement(root, "ModelStructure")
            for fmi2_list, fmi3_tag in _FMI3_UNKNOWNS.items():
                for unknown in element.findall(f"{fmi2_list}/Unknown"):
                    attributes = {"valueReference": reference[unknown.get("index")]}
                    if "dependencies" in unknown.attrib:
                        attributes["dependencies"] = " ".join(reference[i] for i in unknown.get("dependencies").split())
                    if "dependenciesKind" in unknown.attrib:
                        attributes["dependenciesKind"] = unknown.get("dependenciesKind")
                    ET.SubElement(structure, fmi3_tag, attributes)
        else:
            raise FMUBuildError(f"<{element.tag}> has no FMI 3.0 conversion (yet)")

    build = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    identifier = fmi2.find("CoSimulation").get("modelIdentifier")
    configuration = ET.SubElement(build, "BuildConfiguration", {"modelIdentifier": identifier})
    source_files = ET.SubElement(configuration, "SourceFileSet", {"language": "C99"})
    for file in fmi2.findall("CoSimulation/SourceFiles/File"):
        name = FMI_LAYERS[3] if file.get("name") == FMI_LAYERS[2] else file.get("name")
        ET.SubElement(source_files, "SourceFile", {"name": name})

    def document(element: ET.Element) -> bytes:
        ET.indent(element, "  ")
        return ET.tostring(element, encoding="UTF-8", xml_declaration=True) + b"\n"

    return document(root), document(build)


def _descriptions(model_dir: Path, fmi_version: int) -> dict[str, bytes]:
    """The description files of the FMU by their path in it."""
    fmi2_model_description = (model_dir / "modelDescription.xml").read_bytes()
    if fmi_version == 2:
        return {"modelDescription.xml": fmi2_model_description}
    model_description, build_description = fmi3_descriptions(fmi2_model_description)
    return {"modelDescription.xml": model_description, "sources/buildDescription.xml": build_description}


# ------------------------------------------------------------------ building


def _digest(descriptions: dict[str, bytes], sources: list[Path], command: list[str], platform: str) -> str:
    h = hashlib.sha256()
    files = [*descriptions.items(), *((path.name, path.read_bytes()) for path in sources)]
    for name, content in files:
        h.update(name.encode() + b"\0" + content + b"\0")
    h.update(" ".join(command).encode())
    h.update(platform.encode())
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


def _compile(
    model: str, platform: str, descriptions: dict[str, bytes], source_files: list[Path], compiler: str, target: Path
) -> None:
    with tempfile.TemporaryDirectory(prefix=f"{model}-build-") as tmp:
        staging = Path(tmp) / model
        sources = staging / "sources"
        sources.mkdir(parents=True)
        for name, content in descriptions.items():
            (staging / name).write_bytes(content)
        for path in source_files:
            shutil.copy2(path, sources)
        binary_dir = staging / "binaries" / platform
        binary_dir.mkdir(parents=True)
        library = binary_dir / (model + fmpy.sharedLibraryExtension)
        command = [
            compiler,
            *CFLAGS,
            f"-I{sources}",
            f"-I{FMI_HEADERS_DIR}",
            *map(str, sorted(sources.glob("*.c"))),
            "-o",
            str(library),
            "-lm",
        ]
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise FMUBuildError(f"Compiling the {model} FMU failed ({' '.join(command)}):\n{result.stderr}")
        partial = target.with_suffix(f".fmu.{os.getpid()}.tmp")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(staging.rglob("*")):
                if path.is_file():
                    archive.write(path, path.relative_to(staging).as_posix())
        os.replace(partial, target)


def fmu_path(model: str, force: bool = False, fmi_version: int = 2, models_dir: Path | None = None) -> Path:
    """Path of the built FMU of ``model`` (e.g. ``"BlowOut"``), building it if needed:
    ``<cache>/<model>.fmu`` for FMI 2.0, ``<cache>/<model>-fmi3.fmu`` for FMI 3.0. `models_dir` holds the model's
    folder (the tests keep a model of their own), which compiles with ``envs/fmus/common/``."""
    models_dir = models_dir or MODELS_DIR
    if model not in available_models(models_dir):
        raise ValueError(f"No FMU source named {model!r}; available: {', '.join(available_models(models_dir))}")
    if fmi_version not in FMI_LAYERS:
        raise ValueError(f"fmi_version must be one of {', '.join(map(str, FMI_LAYERS))}, got {fmi_version!r}")
    compiler = find_compiler()
    descriptions = _descriptions(models_dir / model, fmi_version)
    source_files = _source_files(models_dir / model, fmi_version)
    # FMI 3.0 names the binaries' folder by platform tuple: x86_64-linux, not linux64
    platform = fmpy.platform if fmi_version == 2 else fmpy.platform_tuple
    digest = _digest(descriptions, source_files, [compiler, *CFLAGS], platform)
    target = cache_dir() / (f"{model}.fmu" if fmi_version == 2 else f"{model}-fmi3.fmu")
    stamp = target.with_suffix(".fmu.sha256")
    with _exclusive(target.with_suffix(".fmu.lock")):
        if force or not target.is_file() or not stamp.is_file() or stamp.read_text() != digest:
            _compile(model, platform, descriptions, source_files, compiler, target)
            stamp.write_text(digest)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m envs.build", description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", help=f"models to build (default: all of {', '.join(available_models())})")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    parser.add_argument(
        "--fmi-version", type=int, choices=sorted(FMI_LAYERS), default=2, help="FMI version of the FMUs to build (default: 2)"
    )
    args = parser.parse_args(argv)
    try:
        for model in args.models or available_models():
            print(fmu_path(model, force=args.force, fmi_version=args.fmi_version))
    except (FMUBuildError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Building the FMUs from source: on demand, when out of date, by command, and a clear
message where no C compiler is installed."""

import os
import shutil
import subprocess
import sys
import zipfile

import pytest

from envs import build


def test_command_builds_and_prints_where_the_fmus_lie(tmp_path):
    env = {**os.environ, "PUMPTURBINE_FMU_CACHE": str(tmp_path)}
    result = subprocess.run(
        [sys.executable, "-m", "envs.build", "BlowOut"], env=env, capture_output=True, text=True, check=True
    )
    path = result.stdout.strip()
    assert path == str(tmp_path / "BlowOut.fmu") and os.path.isfile(path)
    names = zipfile.ZipFile(path).namelist()
    assert "modelDescription.xml" in names and "sources/model.c" in names
    assert any(n.startswith("binaries/") and n.endswith((".so", ".dylib", ".dll")) for n in names)


def test_rebuilds_only_when_the_sources_change(tmp_path, monkeypatch):
    models = tmp_path / "fmus"
    shutil.copytree(build.MODELS_DIR, models)
    monkeypatch.setattr(build, "MODELS_DIR", models)
    monkeypatch.setattr(build, "COMMON_DIR", models / "common")
    monkeypatch.setenv("PUMPTURBINE_FMU_CACHE", str(tmp_path / "cache"))
    first = build.fmu_path("BlowOut")
    stamp = first.stat().st_mtime_ns
    assert build.fmu_path("BlowOut").stat().st_mtime_ns == stamp
    model = models / "BlowOut" / "model.c"
    model.write_text(model.read_text() + "\n/* changed */\n")
    assert build.fmu_path("BlowOut").stat().st_mtime_ns != stamp


def test_a_machine_without_a_compiler_is_told_what_to_install(monkeypatch):
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(build.FMUBuildError, match="No C compiler found.*apt install gcc"):
        build.fmu_path("BlowOut")


def test_compiler_errors_are_reported(tmp_path, monkeypatch):
    models = tmp_path / "fmus"
    shutil.copytree(build.MODELS_DIR, models)
    monkeypatch.setattr(build, "MODELS_DIR", models)
    monkeypatch.setattr(build, "COMMON_DIR", models / "common")
    monkeypatch.setenv("PUMPTURBINE_FMU_CACHE", str(tmp_path / "cache"))
    (models / "BlowOut" / "model.c").write_text("this is not C")
    with pytest.raises(build.FMUBuildError, match="Compiling the BlowOut FMU failed"):
        build.fmu_path("BlowOut")


def test_unknown_model():
    with pytest.raises(ValueError, match="No FMU source named 'Blowout'; available: BlowOut"):
        build.fmu_path("Blowout")

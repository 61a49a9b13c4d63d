"""The FMI 3.0 Reference FMUs (``reference_fmus/``, the Modelica Association's sources), built
with gcc as their CMake build does: FMI 3.0 co-simulation FMUs this project did not write."""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent / "reference_fmus"
MODELS = ("BouncingBall", "Dahlquist", "Feedthrough", "Stair", "StateSpace", "VanDerPol")


def build(model: str, out: Path) -> Path:
    """``out/<model>.fmu`` (FMI 3.0, binaries/x86_64-linux)."""
    so = out / f"{model}.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror",
                    "-DFMI_VERSION=3", "-DDISABLE_PREFIX", f"-I{HERE / 'include'}", f"-I{HERE / model}",
                    "-o", str(so), str(HERE / model / "model.c"), str(HERE / "src" / "fmi3Functions.c"),
                    str(HERE / "src" / "cosimulation.c"), "-lm"], check=True, capture_output=True)
    fmu = out / f"{model}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(HERE / model / "FMI3.xml", "modelDescription.xml")
        z.write(so, f"binaries/x86_64-linux/{model}.so")
    so.unlink()
    return fmu


def build_all(out: Path) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    return {m: build(m, out) for m in MODELS}

"""SSP files written by hand for the generic-master tests (not by this project's exporter)."""

from __future__ import annotations

import csv
import shutil
import zipfile
from pathlib import Path

import numpy as np

NS = ('xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" '
      'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
      'xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" '
      'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" '
      'xmlns:osp="http://opensimulationplatform.com/SSP/OSPAnnotations"')


def value(v) -> str:
    if isinstance(v, bool):
        return f'<ssv:Boolean value="{"true" if v else "false"}"/>'
    if isinstance(v, int):
        return f'<ssv:Integer value="{v}"/>'
    if isinstance(v, float):
        return f'<ssv:Real value="{v!r}"/>'
    return f'<ssv:String value="{v}"/>'


def parameter_set(params: dict, name="p") -> str:
    body = "".join(f'<ssv:Parameter name="{k}">{value(v)}</ssv:Parameter>' for k, v in params.items())
    return f'<ssv:ParameterSet {NS} version="1.0" name="{name}"><ssv:Parameters>{body}</ssv:Parameters>' \
           f'</ssv:ParameterSet>'


def inline_binding(params: dict) -> str:
    return (f"<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>{parameter_set(params)}"
            f"</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>")


def component(name, model, params=None, inner="") -> str:
    binding = inline_binding(params) if params else ""
    return f'<ssd:Component name="{name}" source="resources/{model}.fmu">{inner}{binding}</ssd:Component>'


def connection(a, b, inner="", attrs="") -> str:
    (sa, pa), (sb, pb) = a, b
    return (f'<ssd:Connection startElement="{sa}" startConnector="{pa}" endElement="{sb}" endConnector="{pb}"'
            f"{attrs}>{inner}</ssd:Connection>")


def ssd(name, components, connections=(), stop=None, step=None, system_extra="", root_extra="") -> str:
    conns = f"<ssd:Connections>{''.join(connections)}</ssd:Connections>" if connections else ""
    exp = ""
    if stop is not None:
        ann = ("<ssd:Annotations><ssc:Annotation type=\"com.opensimulationplatform\"><osp:Algorithm>"
               f'<osp:FixedStepAlgorithm baseStepSize="{step}"/></osp:Algorithm></ssc:Annotation></ssd:Annotations>'
               if step else "")
        exp = f'<ssd:DefaultExperiment startTime="0" stopTime="{stop}">{ann}</ssd:DefaultExperiment>'
    return (f'<?xml version="1.0" encoding="UTF-8"?>\n<ssd:SystemStructureDescription {NS} version="1.0" '
            f'name="{name}"><ssd:System name="{name}"><ssd:Elements>{"".join(components)}</ssd:Elements>'
            f"{conns}{system_extra}</ssd:System>{root_extra}{exp}</ssd:SystemStructureDescription>\n")


def package(path, ssd_text, fmus: dict, files: dict | None = None) -> Path:
    """An .ssp with SystemStructure.ssd, resources/<Model>.fmu and more ``files``."""
    path = Path(path)
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ssd_text)
        for model, fmu in fmus.items():
            z.write(fmu, f"resources/{model}.fmu")
        for member, text in (files or {}).items():
            z.writestr(member, text)
    return path


def with_resource(fmu, dest, member, text) -> Path:
    """A copy of an FMU with one more file in its resources/ folder."""
    shutil.copy(fmu, dest)
    with zipfile.ZipFile(dest, "a") as z:
        z.writestr(f"resources/{member}", text)
    return Path(dest)


def results(path) -> dict:
    """results.csv as columns: floats, or str for columns that hold text."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    cols = {}
    for j, name in enumerate(rows[0]):
        vals = [r[j] for r in rows[1:]]
        try:
            cols[name] = np.array([float(v) for v in vals])
        except ValueError:
            cols[name] = vals
    return cols

"""Read and write SSP 1.0 system structure descriptions (``.ssd``) and packages (``.ssp``).

Written: components (FMU source, connectors with causality and type), parameter values
(inline ``ssv:ParameterSet``), connections and a DefaultExperiment with the Open Simulation
Platform's fixed-step annotation (read by libcosim). A component served elsewhere (bridges)
carries an ``org.formation-cosim.remote`` annotation; other tools ignore it.
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from . import checks
from .component import describe_fmu
from .errors import SystemDescriptionError
from .safezip import extract as safe_extract
from .system import ComponentSpec, Connection, System
from .transports import parse_options

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
REMOTE = "org.formation-cosim.remote"
for _p, _u in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("osp", OSP)):
    ET.register_namespace(_p, _u)


def _q(ns, tag):
    return f"{{{ns}}}{tag}"


def _fmt(value, vtype):
    if vtype == "Boolean":
        return "true" if value else "false"
    if vtype == "Integer":
        return str(int(value))
    if vtype == "Real":
        return repr(float(value))
    return str(value)


def to_ssd(system: System, sources: dict, experiment: dict | None = None) -> bytes:
    """The SSD XML of ``system``; ``sources`` maps component -> source attribute (path as
    written in the file)."""
    root = ET.Element(_q(SSD, "SystemStructureDescription"), {"version": "1.0", "name": system.name})
    sysel = ET.SubElement(root, _q(SSD, "System"), {"name": system.name})
    elements = ET.SubElement(sysel, _q(SSD, "Elements"))
    var_cache = {}
    for name, spec in system.components.items():
        if spec.source not in var_cache:
            var_cache[spec.source] = describe_fmu(spec.source)[1]
        variables = var_cache[spec.source]
        comp = ET.SubElement(elements, _q(SSD, "Component"),
                             {"name": name, "type": "application/x-fmu-sharedlibrary", "source": sources[name]})
        conns = ET.SubElement(comp, _q(SSD, "Connectors"))
        for vname, v in variables.items():
            if v.causality in ("input", "output", "parameter"):
                c = ET.SubElement(conns, _q(SSD, "Connector"), {"name": vname, "kind": v.causality})
                attrs = {"unit": v.unit} if v.type == "Real" and v.unit else {}
                ET.SubElement(c, _q(SSC, v.type if v.type != "Enumeration" else "Integer"), attrs)
        if spec.parameters:
            pb = ET.SubElement(ET.SubElement(comp, _q(SSD, "ParameterBindings")), _q(SSD, "ParameterBinding"))
            ps = ET.SubElement(ET.SubElement(pb, _q(SSD, "ParameterValues")), _q(SSV, "ParameterSet"),
                               {"version": "1.0", "name": f"{name}.parameters"})
            params = ET.SubElement(ps, _q(SSV, "Parameters"))
            for pname, value in spec.parameters.items():
                v = variables.get(pname)
                if v is None:
                    raise SystemDescriptionError(f"component '{name}': no parameter named '{pname}'")
                p = ET.SubElement(params, _q(SSV, "Parameter"), {"name": pname})
                ET.SubElement(p, _q(SSV, v.type if v.type != "Enumeration" else "Integer"),
                              {"value": _fmt(value, v.type)})
        if spec.remote:
            ann = ET.SubElement(ET.SubElement(comp, _q(SSD, "Annotations")), _q(SSC, "Annotation"), {"type": REMOTE})
            ET.SubElement(ann, "remote", {k: str(v) for k, v in spec.remote.items()})
    connections = ET.SubElement(sysel, _q(SSD, "Connections"))
    for c in system.connections:
        ET.SubElement(connections, _q(SSD, "Connection"), {
            "startElement": c.src[0], "startConnector": c.src[1], "endElement": c.dst[0], "endConnector": c.dst[1]})
    exp = experiment or {}
    de = ET.SubElement(root, _q(SSD, "DefaultExperiment"), {"startTime": repr(float(exp.get("start", 0.0))),
                                                              "stopTime": repr(float(exp.get("stop", 150.0)))})
    ann = ET.SubElement(ET.SubElement(de, _q(SSD, "Annotations")), _q(SSC, "Annotation"),
                        {"type": "com.opensimulationplatform"})
    alg = ET.SubElement(ann, _q(OSP, "Algorithm"))
    ET.SubElement(alg, _q(OSP, "FixedStepAlgorithm"), {"baseStepSize": repr(float(exp.get("step", 0.01)))})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def write_ssp(system: System, path, experiment: dict | None = None) -> Path:
    """Write a ``.ssp`` package (SystemStructure.ssd + resources/<Model>.fmu) or, for a path
    ending in ``.ssd``, the SSD alone with sources relative to it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".ssd":
        import os

        sources = {n: os.path.relpath(Path(s.source).resolve(), path.parent.resolve()).replace("\\", "/")
                   for n, s in system.components.items()}
        path.write_bytes(to_ssd(system, sources, experiment))
        return path
    files = {}
    sources = {}
    for n, s in system.components.items():
        base = Path(s.source).name
        if base in files and files[base] != Path(s.source).resolve():
            base = f"{Path(s.source).stem}_{len(files)}.fmu"
        files[base] = Path(s.source).resolve()
        sources[n] = f"resources/{base}"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", to_ssd(system, sources, experiment))
        for base, src in sorted(files.items()):
            z.write(src, f"resources/{base}")
    return path


def _parse_value(el, where):
    tag = el.tag.split("}")[-1]
    raw = el.get("value")
    if raw is None:
        raise SystemDescriptionError(f"{where}: value missing")
    try:
        if tag == "Real":
            return checks.number(raw, where, err=SystemDescriptionError)
        if tag in ("Integer", "Enumeration"):
            return int(raw)
        if tag == "Boolean":
            if raw not in ("true", "false", "1", "0"):
                raise ValueError(raw)
            return raw in ("true", "1")
        return raw
    except ValueError:
        raise SystemDescriptionError(f"{where}: {raw!r} is not a valid {tag}") from None


def read_ssd(path, base_dir=None, label=None) -> tuple[System, dict]:
    """Parse an SSD file: (System, experiment dict with start/stop/step where given)."""
    path = Path(path)
    base = Path(base_dir) if base_dir else path.parent
    where = label or path  # errors name the user's file, never a temporary folder
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise SystemDescriptionError(f"{where}: not well-formed XML ({exc})") from None
    if root.tag != _q(SSD, "SystemStructureDescription"):
        raise SystemDescriptionError(f"{where}: root element is {root.tag}, expected ssd:SystemStructureDescription")
    sysel = root.find(_q(SSD, "System"))
    if sysel is None:
        raise SystemDescriptionError(f"{where}: no ssd:System element")
    system = System(sysel.get("name") or root.get("name") or path.stem, {}, [])
    if sysel.find(f"{_q(SSD, 'Elements')}/{_q(SSD, 'Component')}") is None:
        raise SystemDescriptionError(f"{where}: ssd:System '{system.name}' has no ssd:Component")
    for comp in sysel.iterfind(f"{_q(SSD, 'Elements')}/{_q(SSD, 'Component')}"):
        name, source = comp.get("name"), comp.get("source")
        if not name or not source:
            raise SystemDescriptionError(f"{where}: ssd:Component without name or source")
        if name in system.components:
            raise SystemDescriptionError(f"{where}: component '{name}' defined twice")
        params = {}
        for p in comp.iter(_q(SSV, "Parameter")):
            pname = p.get("name")
            vals = list(p)
            if not pname or len(vals) != 1:
                raise SystemDescriptionError(f"{where}: component '{name}': malformed ssv:Parameter {pname!r}")
            params[pname] = _parse_value(vals[0], f"{where}: component '{name}' parameter '{pname}'")
        remote = None
        for ann in comp.iter(_q(SSC, "Annotation")):
            if ann.get("type") == REMOTE and ann.find("remote") is not None:
                remote = dict(ann.find("remote").attrib)
                parse_options(remote, f"{where}: component '{name}' remote annotation", SystemDescriptionError)
        src_path = (base / source).resolve()
        system.components[name] = ComponentSpec(name, str(src_path), params, remote)
    for c in sysel.iterfind(f"{_q(SSD, 'Connections')}/{_q(SSD, 'Connection')}"):
        a = [c.get(k) for k in ("startElement", "startConnector", "endElement", "endConnector")]
        if not all(a):
            raise SystemDescriptionError(f"{where}: ssd:Connection missing an attribute ({c.attrib})")
        system.connections.append(Connection((a[0], a[1]), (a[2], a[3])))
    experiment = {}
    de = root.find(_q(SSD, "DefaultExperiment"))
    if de is not None:
        for key, attr in (("start", "startTime"), ("stop", "stopTime")):
            if de.get(attr) is not None:
                experiment[key] = checks.number(de.get(attr), f"{where}: ssd:DefaultExperiment {attr}",
                                                err=SystemDescriptionError)
        fs = de.find(f".//{_q(OSP, 'FixedStepAlgorithm')}")
        if fs is not None and fs.get("baseStepSize"):
            experiment["step"] = checks.number(fs.get("baseStepSize"), f"{where}: FixedStepAlgorithm baseStepSize",
                                               checks.MIN_STEP, 10.0, err=SystemDescriptionError)
    return system, experiment


_SSP_DIRS: list = []


def read_ssp(path) -> tuple[System, dict]:
    """Read a ``.ssp`` package (extracted to a temporary folder) or an ``.ssd`` file."""
    path = Path(path)
    if not path.is_file():
        raise SystemDescriptionError(f"system file not found: {path}")
    if path.suffix == ".ssd":
        return read_ssd(path)
    if not zipfile.is_zipfile(path):
        raise SystemDescriptionError(f"{path}: not an SSP package (zip) nor an .ssd file")
    with zipfile.ZipFile(path) as z:
        if "SystemStructure.ssd" not in z.namelist():
            raise SystemDescriptionError(f"{path}: no SystemStructure.ssd in the package")
    d = Path(tempfile.mkdtemp(prefix="formation_ssp_"))
    _SSP_DIRS.append(d)
    safe_extract(path, d, what="SSP package")
    return read_ssd(d / "SystemStructure.ssd", label=f"{path}!SystemStructure.ssd")


def _cleanup():
    for d in _SSP_DIRS:
        shutil.rmtree(d, ignore_errors=True)


import atexit  # noqa: E402

atexit.register(_cleanup)

"""Read and write SSP 1.0 system structure descriptions (``.ssd``) and packages (``.ssp``).

Written: components (FMU source, connectors with causality and type), parameter values
(inline ``ssv:ParameterSet``), connections and a DefaultExperiment with the Open Simulation
Platform's fixed-step annotation (read by libcosim). A component served elsewhere (bridges)
carries an ``org.formation-cosim.remote`` annotation; other tools ignore it. Component names
have no dots (:func:`.ssp_names.ssp_name`): the project's own names are in the system's
``org.formation-cosim.names`` annotation.
"""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .component import describe_fmu
from .context import CONTEXT
from .errors import SystemDescriptionError
from .safezip import extract as safe_extract
from .safezip import owned_tempdir
from .ssp_names import NAMES, OMS, ssp_names
from .ssp_read import OSP, REMOTE, SSC, SSD, SSV, read_ssd
from .system import Linear, Mapping, System

for _p, _u in (("ssd", SSD), ("ssc", SSC), ("ssv", SSV), ("osp", OSP), ("oms", OMS)):
    ET.register_namespace(_p, _u)


# Every component's inline parameter set carries this one name: masters that treat named sets
# as alternatives (ecos applies only the set named in init(parameter_set=...)) apply all of
# them with one name; libcosim and fmpy apply inline bindings whatever their name.
PARAMETER_SET = "default"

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


def _write_transform(parent, transform, vtype):
    if isinstance(transform, Linear):
        ET.SubElement(parent, _q(SSC, "LinearTransformation"), {"factor": repr(transform.factor),
                                                                "offset": repr(transform.offset)})
    elif isinstance(transform, Mapping):
        kind = {"Boolean": "Boolean", "String": "Enumeration"}.get(vtype, "Integer")
        m = ET.SubElement(parent, _q(SSC, f"{kind}MappingTransformation"))
        for a, b in transform.table:
            ET.SubElement(m, _q(SSC, "MapEntry"), {"source": _fmt(a, kind), "target": _fmt(b, kind)})
    else:
        raise SystemDescriptionError(f"a connection transformation of type {type(transform).__name__} cannot be "
                                     f"written to SSP")


def schema_errors(ssd: bytes) -> list[str]:
    """What the SSP 1.0 schema (the XSD that fmpy ships) finds wrong in an SSD; [] if valid."""
    import fmpy
    from lxml import etree

    xsd = Path(fmpy.__file__).resolve().parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    doc = etree.fromstring(ssd)
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def _system_annotations(sysel, alias: dict, step: float) -> None:
    """OMSimulator's (first: it reads only the first annotation of a system, and without it
    does not know the system is a co-simulation: "[NewSystem] internal error"), then the
    project's names of the components (ssp_names.NAMES)."""
    anns = ET.SubElement(sysel, _q(SSD, "Annotations"))
    oms = ET.SubElement(ET.SubElement(anns, _q(SSC, "Annotation"), {"type": "org.openmodelica"}),
                        _q(OMS, "Annotations"))
    ET.SubElement(ET.SubElement(oms, _q(OMS, "SimulationInformation")), _q(OMS, "FixedStepMaster"),
                  {"description": "oms-ma", "stepSize": repr(step), "absoluteTolerance": "0.0001",
                   "relativeTolerance": "0.0001"})
    if any(a != n for n, a in alias.items()):
        ann = ET.SubElement(anns, _q(SSC, "Annotation"), {"type": NAMES})
        names = ET.SubElement(ann, "names")  # an ssc:Annotation holds one element
        for n, a in alias.items():
            ET.SubElement(names, "component", {"ssp": a, "name": n})


def to_ssd(system: System, sources: dict, experiment: dict | None = None) -> bytes:
    """The SSD XML of ``system``; ``sources`` maps component -> source attribute (path as
    written in the file)."""
    root = ET.Element(_q(SSD, "SystemStructureDescription"), {"version": "1.0", "name": system.name})
    sysel = ET.SubElement(root, _q(SSD, "System"), {"name": system.name})
    elements = ET.SubElement(sysel, _q(SSD, "Elements"))
    var_cache = {}
    alias = ssp_names(system.components)
    for name, spec in system.components.items():
        if spec.source not in var_cache:
            var_cache[spec.source] = describe_fmu(spec.source)[1]
        variables = var_cache[spec.source]
        comp = ET.SubElement(elements, _q(SSD, "Component"),
                             {"name": alias[name], "type": "application/x-fmu-sharedlibrary", "source": sources[name]})
        conns = ET.SubElement(comp, _q(SSD, "Connectors"))
        for vname, v in variables.items():
            # no String parameter connector (OMSimulator refuses them); a binding still sets it
            if v.causality in ("input", "output") or (v.causality == "parameter" and v.type != "String"):
                c = ET.SubElement(conns, _q(SSD, "Connector"), {"name": vname, "kind": v.causality})
                attrs = {"unit": v.unit} if v.type == "Real" and v.unit else {}
                ET.SubElement(c, _q(SSC, v.type if v.type != "Enumeration" else "Integer"), attrs)
        if spec.parameters:
            pb = ET.SubElement(ET.SubElement(comp, _q(SSD, "ParameterBindings")), _q(SSD, "ParameterBinding"))
            ps = ET.SubElement(ET.SubElement(pb, _q(SSD, "ParameterValues")), _q(SSV, "ParameterSet"),
                               {"version": "1.0", "name": PARAMETER_SET})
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
    if system.connections:  # the schema wants at least one ssd:Connection in ssd:Connections
        connections = ET.SubElement(sysel, _q(SSD, "Connections"))
        for c in system.connections:
            conn = ET.SubElement(connections, _q(SSD, "Connection"), {
                "startElement": alias[c.src[0]], "startConnector": c.src[1], "endElement": alias[c.dst[0]],
                "endConnector": c.dst[1]})
            if c.transform is not None:
                # the transformation is the whole conversion: no unit conversion on top of it
                conn.set("suppressUnitConversion", "true")
                _write_transform(conn, c.transform, var_cache[system.components[c.src[0]].source][c.src[1]].type)
    exp = experiment or {}
    _system_annotations(sysel, alias, float(exp.get("step", 0.01)))
    de = ET.SubElement(root, _q(SSD, "DefaultExperiment"), {"startTime": repr(float(exp.get("start", 0.0))),
                                                              "stopTime": repr(float(exp.get("stop", 150.0)))})
    ann = ET.SubElement(ET.SubElement(de, _q(SSD, "Annotations")), _q(SSC, "Annotation"),
                        {"type": "com.opensimulationplatform"})
    alg = ET.SubElement(ann, _q(OSP, "Algorithm"))
    ET.SubElement(alg, _q(OSP, "FixedStepAlgorithm"), {"baseStepSize": repr(float(exp.get("step", 0.01)))})
    ET.indent(root)
    data = b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
    errors = schema_errors(data)
    if errors:  # never write a file other tools refuse
        raise SystemDescriptionError(f"system '{system.name}': the SSD would not be valid SSP 1.0 ({errors[0]})")
    return data


def write_ssp(system: System, path, experiment: dict | None = None) -> Path:
    """Write a ``.ssp`` package (SystemStructure.ssd + resources/<Model>.fmu) or, for a path
    ending in ``.ssd``, the same unpacked: the SSD with its FMUs in ``resources/`` beside it (a
    reader takes only the files of an SSP's own folder)."""
    path = Path(path)
    if path.suffix not in (".ssp", ".ssd"):
        raise SystemDescriptionError(f"{path}: a system is written as .ssp (a package with the FMUs) or .ssd "
                                     f"(the description, its FMUs in resources/ beside it), not "
                                     f"{path.suffix or 'a file without suffix'}")
    path.parent.mkdir(parents=True, exist_ok=True)
    files = {}
    sources = {}
    for n, s in system.components.items():
        base = Path(s.source).name
        if base in files and files[base] != Path(s.source).resolve():
            base = f"{Path(s.source).stem}_{len(files)}.fmu"
        files[base] = Path(s.source).resolve()
        sources[n] = f"resources/{base}"
    if path.suffix == ".ssd":
        (path.parent / "resources").mkdir(exist_ok=True)
        for base, src in sorted(files.items()):
            if src != (path.parent / "resources" / base).resolve():
                shutil.copyfile(src, path.parent / "resources" / base)
        path.write_bytes(to_ssd(system, sources, experiment))
        return path
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", to_ssd(system, sources, experiment))
        for base, src in sorted(files.items()):
            z.write(src, f"resources/{base}")
    return path


def read_ssp(path) -> tuple[System, dict]:
    """Read a ``.ssp`` package (extracted to a temporary folder), an ``.ssd`` file, or a single
    ``.fmu`` as a system of one component (:func:`fmu_system`)."""
    path = Path(path)
    if not path.is_file():
        raise SystemDescriptionError(f"system file not found: {path}")
    if path.suffix.lower() == ".fmu":
        return fmu_system(path)
    if path.suffix == ".ssd":
        return read_ssd(path)
    if not zipfile.is_zipfile(path):
        raise SystemDescriptionError(f"{path}: not an SSP package (zip) nor an .ssd file")
    with zipfile.ZipFile(path) as z:
        if "SystemStructure.ssd" not in z.namelist():
            raise SystemDescriptionError(f"{path}: no SystemStructure.ssd in the package")
    d = Path(owned_tempdir("ssp"))
    CONTEXT.ssp_dirs.append(d)  # removed at exit (context.py)
    safe_extract(path, d, what="SSP package")
    return read_ssd(d / "SystemStructure.ssd", label=f"{path}!SystemStructure.ssd", home=path.parent)


def fmu_system(path) -> tuple[System, dict]:
    """One FMU as a system (as ``fmpy simulate`` runs it): one component named after the file,
    no connections, and the FMU's DefaultExperiment as the system's."""
    path = Path(path)
    md, _ = describe_fmu(path)
    name = "".join(c if c.isalnum() or c in "_-" else "_" for c in path.stem) or "fmu"
    system = System(name, {}, [])
    system.add(name, str(path))
    de = md.defaultExperiment
    experiment = {}
    if de is not None:
        for key, attr in (("start", "startTime"), ("stop", "stopTime"), ("step", "stepSize")):
            value = getattr(de, attr, None)
            if value not in (None, ""):
                experiment[key] = float(value)
    return system, experiment


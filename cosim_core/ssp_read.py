"""Read SSP 1.0 system structure descriptions (``.ssd``) of any origin into a :class:`System`.

Read and applied: FMU components (co-simulation), their connectors (checked against the FMU),
connections with their transformations (linear, Boolean/Integer/Enumeration mappings) and the
unit conversions of ``ssc:Units``, parameter bindings on components and on the system (inline
``ssv:ParameterSet`` or ``.ssv`` files, relative to the SSD or to the component's resources,
``prefix``, parameter mappings inline or from ``.ssm`` files), the DefaultExperiment (start,
stop, and the Open Simulation Platform's fixed step). What a system uses and this reader does
not support (nested systems, signal dictionaries, model-exchange-only components, connectors
of the system itself that feed an element) is refused with the element named; parameter names
that match no variable are ignored as SSP says, and listed in ``system.annotations``.
"""

from __future__ import annotations

import logging
import os
import zipfile
from pathlib import Path
from urllib.parse import unquote, urlparse
from xml.etree import ElementTree as ET

from . import checks
from .component import describe_fmu
from .errors import SystemDescriptionError
from .model import elements
from .ssp_names import FMU_TYPE, NAMES, OSP, REMOTE, SEARCH_ENV, SSC, SSD, SSM, SSV, _q, _tag  # noqa: F401
from .ssp_values import Units, _bool, _compose, _parse_value, _transform
from .system import ComponentSpec, Connection, System
from .transports import from_file

logger = logging.getLogger(__name__)


class Reader:
    """One SSD file (and the files it refers to)."""

    def __init__(self, path, base_dir=None, label=None, home=None):
        self.path = Path(path)
        self.base = Path(base_dir) if base_dir else self.path.parent
        self.home = Path(home) if home else self.path.parent  # the user's file's folder (an .ssp's, not its package's)
        self.where = label or str(self.path)  # errors name the user's file, never a temporary folder
        self.units = Units()
        self.fmus = {}  # component -> (model description, variables)
        self.ignored = []
        self.connector_units = {}  # (component, connector) -> unit declared in the SSD
        self.roots = [self.base.resolve()] + search_folders()  # every source resolves inside one
        self.alias = {}  # SSP name -> the project's name (the names annotation)
        self.names = {}  # SSP name -> component name, every component

    def fail(self, msg):
        raise SystemDescriptionError(f"{self.where}: {msg}")

    def _xml(self, path, what):
        try:
            return ET.parse(path).getroot()
        except ET.ParseError as exc:
            self.fail(f"{what}: not well-formed XML ({exc})")
        except OSError as exc:
            self.fail(f"{what}: cannot be read ({exc.strerror or exc})")

    def resolve(self, uri: str, what: str = "") -> Path:
        """The file ``uri`` names, inside the package (or the SSD's folder) or a folder of
        ``FORMATION_SSP_PATH``: an SSP never reads what its author did not ship with it."""
        what = f"{what}: " if what else ""
        parsed = urlparse(uri)
        if parsed.scheme not in ("", "file"):
            self.fail(f"{what}source {uri!r}: only relative paths and file: URIs are supported")
        p = Path(unquote(parsed.path))
        p = (p if p.is_absolute() else self.base / p).resolve()
        if not any(p.is_relative_to(r) for r in self.roots):
            self.fail(f"{what}source {uri!r} is outside the package: an SSP may name only its own files (a folder "
                      f"meant to be read: --ssp-path DIR or {SEARCH_ENV})")
        return p

    def read(self) -> tuple[System, dict]:
        root = self._xml(self.path, "the SSD")
        if root.tag != _q(SSD, "SystemStructureDescription"):
            if "ssp-standard.org/SSP2/" in root.tag:
                self.fail("an SSP 2.0 system: this master reads SSP 1.0 (its FMUs may be FMI 2.0 or 3.0); "
                          "SSP 2.0 is not read")
            self.fail(f"root element is {root.tag}, expected ssd:SystemStructureDescription")
        sysel = root.find(_q(SSD, "System"))
        if sysel is None:
            self.fail("no ssd:System element")
        units = root.find(_q(SSD, "Units"))
        if units is not None:
            self.units.add_ssc(units)
        system = System(sysel.get("name") or root.get("name") or self.path.stem, {}, [])
        system.annotations["file"] = self.where  # named by later checks of the system
        self._aliases(sysel)
        elements = sysel.find(_q(SSD, "Elements"))
        if elements is None or elements.find(_q(SSD, "Component")) is None:
            self.fail(f"ssd:System '{system.name}' has no ssd:Component")
        for el in elements:
            tag = _tag(el)
            if tag == "System":
                self.fail(f"nested ssd:System '{el.get('name')}': not supported (flatten it into the top system)")
            if tag == "SignalDictionaryReference":
                self.fail(f"ssd:SignalDictionaryReference '{el.get('name')}': signal dictionaries are not supported")
            if tag == "Component":
                self._component(el, system)
        self._bindings(sysel, system, None)
        self._connections(sysel, system)
        if self.ignored:
            logger.warning("%s: parameter values for no variable, ignored (as SSP says): %s", self.where,
                           ", ".join(self.ignored))
            system.annotations["ignored_parameters"] = list(self.ignored)
        return system, self._experiment(root)

    def _aliases(self, sysel):
        """The project's component names (``org.formation-cosim.names``), if the SSD has them."""
        for ann in sysel.iterfind(f"{_q(SSD, 'Annotations')}/{_q(SSC, 'Annotation')}"):
            if ann.get("type") != NAMES:
                continue
            for e in ann.iter("component"):
                ssp, name = e.get("ssp"), e.get("name")
                if not ssp or not name or ssp in self.alias or name in self.alias.values():
                    self.fail(f"annotation {NAMES}: entry ssp={ssp!r} name={name!r} is missing a name or repeats one")
                self.alias[ssp] = name

    def _component(self, comp, system):
        ssp, source = comp.get("name"), comp.get("source")
        if not ssp or not source:
            self.fail("ssd:Component without name or source")
        name = self.alias.get(ssp, ssp)
        if name in system.components or ssp in self.names:
            self.fail(f"component '{ssp}' defined twice")
        self.names[ssp] = name
        ctype = comp.get("type", FMU_TYPE)
        if ctype != FMU_TYPE:
            self.fail(f"component '{name}': type {ctype!r} is not supported (FMUs, {FMU_TYPE})")
        src_path = self.resolve(source, f"component '{name}'")
        try:
            md, variables = describe_fmu(src_path)
        except SystemDescriptionError as exc:
            self.fail(f"component '{name}': {str(exc).replace(str(src_path), repr(source))}")
        if md.coSimulation is None or comp.get("implementation", "any") == "ModelExchange":
            self.fail(f"component '{name}': only co-simulation FMUs are supported "
                      f"(implementation={comp.get('implementation', 'any')!r})")
        self.units.add_fmu(md)
        self.fmus[name] = (md, variables, src_path)
        remote = None
        for ann in comp.iter(_q(SSC, "Annotation")):
            if ann.get("type") == REMOTE and ann.find("remote") is not None:
                where = f"{self.where}: component '{name}' remote annotation"
                remote = from_file(dict(ann.find("remote").attrib), where, SystemDescriptionError, self.home,
                                   search_folders())
        system.components[name] = ComponentSpec(name, str(src_path), {}, remote)
        self._connectors(comp, name, variables)
        self._bindings(comp, system, name)

    def _connectors(self, comp, name, variables):
        for c in comp.iterfind(f"{_q(SSD, 'Connectors')}/{_q(SSD, 'Connector')}"):
            cname = c.get("name")
            v = _var(variables, cname)
            where = f"component '{name}' connector '{cname}'"
            if v is None:
                self.fail(f"{where}: the FMU has no variable of that name")
            kinds = {"input": ("input",), "output": ("output",), "parameter": ("parameter",),
                     "calculatedParameter": ("calculatedParameter",), "inout": ("input", "output")}
            if c.get("kind") in kinds and v.causality not in kinds[c.get("kind")]:
                self.fail(f"{where}: kind {c.get('kind')} but the FMU's variable is a {v.causality}")
            types = [_tag(t) for t in c if _tag(t) in ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")]
            vtype = "Binary" if v.base == "Binary" else v.type
            if types and types[0] != vtype and {types[0], vtype} != {"Integer", "Enumeration"}:
                self.fail(f"{where}: declared {types[0]} but the FMU's variable is {v.base or v.type}")
            real = c.find(_q(SSC, "Real"))
            if real is not None and real.get("unit"):
                self.connector_units[(name, cname)] = real.get("unit")

    # parameter bindings -----------------------------------------------------------------

    def _bindings(self, el, system, comp):
        """Apply the ParameterBindings of a component (``comp``) or of the system (None)."""
        for i, pb in enumerate(el.iterfind(f"{_q(SSD, 'ParameterBindings')}/{_q(SSD, 'ParameterBinding')}"), 1):
            where = f"{'system' if comp is None else f'component {comp!r}'} ParameterBinding #{i}"
            values = self._parameter_set(pb, comp, where)
            mapping = self._mapping(pb, comp, where)
            prefix = pb.get("prefix", "")
            for pname, (ptype, value, unit) in values.items():
                name = prefix + pname
                target, transform = mapping.get(name, (name, None))
                if transform is not None:
                    value = transform(value)
                self._assign(system, comp, target, ptype, value, unit, where)

    def _parameter_set(self, pb, comp, where) -> dict:
        source = pb.get("source")
        inline = pb.find(_q(SSD, "ParameterValues"))
        if source:
            if pb.get("sourceBase", "SSD") == "component":
                if comp is None:
                    self.fail(f"{where}: sourceBase=\"component\" on the system")
                root = self._from_fmu(comp, source, where)
            else:
                root = self._xml(self.resolve(source, where), f"{where}: {source}")
        elif inline is not None and inline.find(_q(SSV, "ParameterSet")) is not None:
            root = inline.find(_q(SSV, "ParameterSet"))
        else:
            self.fail(f"{where}: neither a source nor an inline ssv:ParameterSet")
        if root.tag != _q(SSV, "ParameterSet"):
            self.fail(f"{where}: {source or 'ParameterValues'} is not an ssv:ParameterSet")
        units = root.find(_q(SSV, "Units"))
        if units is not None:
            self.units.add_ssc(units)
        out = {}
        for p in root.iter(_q(SSV, "Parameter")):
            pname, vals = p.get("name"), [x for x in p if _tag(x) != "Annotations"]
            if not pname or len(vals) != 1:
                self.fail(f"{where}: malformed ssv:Parameter {pname!r}")
            ptype, value = _parse_value(vals[0], f"{self.where}: {where} parameter '{pname}'")
            out[pname] = (ptype, value, vals[0].get("unit") if ptype == "Real" else None)
        return out

    def _from_fmu(self, comp, source, where):
        fmu, _, path = self.fmus[comp]
        member = "resources/" + source.lstrip("/")
        try:
            with zipfile.ZipFile(path) as z:
                data = z.read(member)
        except (KeyError, OSError, zipfile.BadZipFile):
            self.fail(f"{where}: no {member} in the FMU of component '{comp}' ({fmu.modelName})")
        try:
            return ET.fromstring(data)
        except ET.ParseError as exc:
            self.fail(f"{where}: {member} in the FMU: not well-formed XML ({exc})")

    def _mapping(self, pb, comp, where) -> dict:
        pm = pb.find(_q(SSD, "ParameterMapping"))
        if pm is None:
            return {}
        if pm.get("source"):
            root = self._xml(self.resolve(pm.get("source"), where), f"{where}: {pm.get('source')}")
        else:
            root = pm.find(_q(SSM, "ParameterMapping"))
        if root is None or root.tag != _q(SSM, "ParameterMapping"):
            self.fail(f"{where}: the ParameterMapping is not an ssm:ParameterMapping")
        out = {}
        for e in root.iter(_q(SSM, "MappingEntry")):
            out[e.get("source")] = (e.get("target"), _transform(e, f"{self.where}: {where} mapping entry "
                                                                     f"{e.get('source')!r}"))
        return out

    def _assign(self, system, comp, target, ptype, value, unit, where):
        """One parameter value onto a variable: ``target`` is the variable of ``comp``, or, for
        a system binding, ``<component>.<variable>`` (the longest component name that fits)."""
        if comp is None:
            owners = [n for n in self.names if target.startswith(n + ".")]
            if not owners:
                self.ignored.append(target)
                return
            ssp = max(owners, key=len)
            comp, target = self.names[ssp], target[len(ssp) + 1:]
        variables = self.fmus[comp][1]
        v = variables.get(target)
        if v is None or not v.settable:
            self.ignored.append(f"{comp}.{target}")
            return
        vtype = "Integer" if v.type == "Enumeration" else v.type
        if ptype == "Enumeration":
            value = self._enum_value(comp, v, value, where)
        elif ptype == "Real" and vtype == "Real":
            conv = self.units.conversion(unit, v.unit, f"{where} parameter '{target}'")
            value = conv(value) if conv else value
        elif ptype != vtype and not (ptype == "Integer" and vtype == "Real"):
            self.fail(f"{where}: parameter '{target}' of component '{comp}' is {v.type}, the value is {ptype}")
        system.components[comp].parameters[target] = float(value) if vtype == "Real" else value

    def _enum_value(self, comp, v, item, where):
        md = self.fmus[comp][0]
        for t in getattr(md, "typeDefinitions", None) or ():
            for it in getattr(t, "items", None) or ():
                if it.name == item and v.declaredType is not None and t.name == v.declaredType.name:
                    return int(it.value)
        self.fail(f"{where}: no item {item!r} in the enumeration type of '{comp}'.'{v.name}'")

    # connections ------------------------------------------------------------------------

    def _connections(self, sysel, system):
        units = self.connector_units
        for i, c in enumerate(sysel.iterfind(f"{_q(SSD, 'Connections')}/{_q(SSD, 'Connection')}"), 1):
            a = [c.get(k) for k in ("startElement", "startConnector", "endElement", "endConnector")]
            where = f'connection #{i} "{a[0]}"."{a[1]}" -> "{a[2]}"."{a[3]}"'
            if not a[1] or not a[3]:
                self.fail(f"{where}: startConnector and endConnector are required")
            if not a[2]:  # to a connector of the system: an exposed output, recorded anyway
                continue
            if not a[0]:
                self.fail(f"{where}: from a connector of the system itself: not supported (a system input has "
                          f"nothing to feed it at the top level)")
            for comp in (a[0], a[2]):
                if comp not in self.names:
                    self.fail(f"{where}: no component named '{comp}' (components: {', '.join(self.names)})")
            a[0], a[2] = self.names[a[0]], self.names[a[2]]
            src, dst = _var(self.fmus[a[0]][1], a[1]), _var(self.fmus[a[2]][1], a[3])
            transform = _transform(c, f"{self.where}: {where}")
            suppress = _bool(c.get("suppressUnitConversion", "false"), f"{where} suppressUnitConversion")
            if src is not None and dst is not None and src.type == "Real" and not suppress:
                conv = self.units.conversion(units.get((a[0], a[1]), src.unit), units.get((a[2], a[3]), dst.unit),
                                             f"{self.where}: {where}")
                try:
                    transform = _compose(conv, transform)
                except SystemDescriptionError as exc:
                    self.fail(f"{where}: {exc}")
            system.connections.append(Connection((a[0], a[1]), (a[2], a[3]), transform))

    def _experiment(self, root) -> dict:
        experiment = {}
        de = root.find(_q(SSD, "DefaultExperiment"))
        if de is not None:
            for key, attr in (("start", "startTime"), ("stop", "stopTime")):
                if de.get(attr) is not None:
                    experiment[key] = checks.number(de.get(attr), f"{self.where}: ssd:DefaultExperiment {attr}",
                                                    err=SystemDescriptionError)
            fs = de.find(f".//{_q(OSP, 'FixedStepAlgorithm')}")
            if fs is not None and fs.get("baseStepSize"):
                experiment["step"] = checks.number(fs.get("baseStepSize"),
                                                   f"{self.where}: FixedStepAlgorithm baseStepSize",
                                                   checks.MIN_STEP, 10.0, err=SystemDescriptionError)
        return experiment


def search_folders() -> list:
    """The folders of ``FORMATION_SSP_PATH`` an SSP may name files in beside its own."""
    return [Path(d).expanduser().resolve() for d in os.environ.get(SEARCH_ENV, "").split(os.pathsep) if d]


def read_ssd(path, base_dir=None, label=None, home=None) -> tuple[System, dict]:
    """Parse an SSD file: (System, experiment dict with start/stop/step where given); ``home``:
    the folder of the user's file (default the SSD's), where the files its remotes read are."""
    return Reader(path, base_dir, label, home).read()


def _var(variables, name):
    """The variable ``name``, or for an FMI 3.0 array its first element (None if neither)."""
    names = elements(variables, name)
    return variables[names[0]] if names else None

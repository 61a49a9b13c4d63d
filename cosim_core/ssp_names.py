"""The names of SSP 1.0 a reader and a writer share: namespaces, the FMU type, annotations."""

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SSM = "http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OMS = "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"  # OMSimulator's
REMOTE = "org.formation-cosim.remote"
FMU_TYPE = "application/x-fmu-sharedlibrary"
SEARCH_ENV = "FORMATION_SSP_PATH"  # folders (os.pathsep) an SSP may also name files in: `--ssp-path`
DIMS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _q(ns, tag):
    return f"{{{ns}}}{tag}"


def _tag(el):
    return el.tag.split("}")[-1]

# Component names in an exported SSP have no dots: SSP tools read a dot in a component name as
# a path (OMSimulator: system "leader", component "plant"), and a system-level binding
# "<component>.<variable>" would be ambiguous. The project's names are kept in this annotation
# of the ssd:System, so a reader that knows it reports "leader.plant" again.
NAMES = "org.formation-cosim.names"


def ssp_name(name: str) -> str:
    """The name a component of this project has in an exported SSP (``leader.plant`` ->
    ``leader_plant``)."""
    return name.replace(".", "_")


def ssp_names(names) -> dict:
    """project name -> SSP name for the components ``names``; a clash is an error."""
    from .errors import SystemDescriptionError

    out, seen = {}, {}
    for n in names:
        s = ssp_name(n)
        if s in seen:
            raise SystemDescriptionError(f"components '{seen[s]}' and '{n}' would both be named '{s}' in SSP "
                                         f"(dots become underscores there): rename one")
        seen[s], out[n] = n, s
    return out

"""The names of SSP 1.0 a reader and a writer share: namespaces, the FMU type, annotations."""

SSD = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
SSM = "http://ssp-standard.org/SSP1/SystemStructureParameterMapping"
OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
REMOTE = "org.formation-cosim.remote"
FMU_TYPE = "application/x-fmu-sharedlibrary"
SEARCH_ENV = "FORMATION_SSP_PATH"  # folders (os.pathsep) an SSP may also name files in: `--ssp-path`
DIMS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


def _q(ns, tag):
    return f"{{{ns}}}{tag}"


def _tag(el):
    return el.tag.split("}")[-1]

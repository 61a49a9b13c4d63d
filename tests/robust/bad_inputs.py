"""Bad scenario values: (file text, what the one-line error must say). Shared by the robust
tests and scripts/bad_inputs.py."""

BAD_SCENARIOS = {
    "stop_inf": ("[run]\nstop = inf\n", "[run] stop"),
    "stop_nan": ("[run]\nstop = nan\n", "[run] stop"),
    "compare_5": ("compare = 5\n", "[compare]"),
    "remote_5": ("remote = 5\n", "remote must be tables"),
    "type_list": ('[[attack]]\nrobot = "f1"\ntype = ["fdi"]\nonset = 1\n', "type must be one of"),
    "connect_garbage": ('[remote."leader.ctrl"]\ntransport = "zenoh"\nconnect = "garbage"\n', "not an endpoint"),
    "timeout_abc": ('[remote."leader.ctrl"]\ntransport = "zenoh"\ntimeout = "abc"\n', "timeout: expected a number"),
    "timout_typo": ('[remote."leader.ctrl"]\ntransport = "zenoh"\ntimout = 1.0\n', "unknown key 'timout'"),
    "base_id_zz": ('[remote."f1.ctrl"]\ntransport = "can"\nbase_id = "zz"\n', "base_id: expected an integer"),
    "node_ids_ab": ('[remote."leader.plant"]\ntransport = "odrive"\nnode_ids = "a,b"\n',
                    "node_ids: expected an integer"),
    "threshold_nan": ("[detector]\nthreshold = nan\n", "[detector] threshold"),
    "threshold_zero": ("[detector]\nthreshold = 0.0\n", "[detector] threshold"),
    "onset_nan": ('[[attack]]\nrobot = "f1"\ntype = "fdi"\nonset = nan\n', "onset"),
    "step_tiny": ("[run]\nstep = 1e-300\n", "[run] step"),
    "too_many_steps": ("[run]\nstep = 1e-6\nstop = 1e6\n", "communication steps"),
    "robots_10000": ("[formation]\nrobots = 10000\n", "[formation] robots"),
    "name_traversal": ('name = "../../x"\n', "not a safe name"),
    "topology": ('[formation]\ntopology = "ring"\n', "[formation] topology"),
}


SSD_NS = 'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"'


def ssp_file(path, fmus, components: dict, connections=(), sources: dict | None = None):
    """An .ssp at ``path``: ``components`` name -> model (its FMU from ``fmus`` packed in
    resources/), each named by ``sources[name]`` if given (else its resources/ entry);
    ``connections``: ((comp, var), (comp, var)) pairs."""
    import zipfile

    sources = sources or {}
    comps = "".join(f'<ssd:Component name="{n}" source="{sources.get(n, f"resources/{m}.fmu")}"/>'
                    for n, m in components.items())
    conns = "".join(f'<ssd:Connection startElement="{a}" startConnector="{b}" endElement="{c}" endConnector="{d}"/>'
                    for (a, b), (c, d) in connections)
    ssd = (f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="s"><ssd:System name="s">'
           f'<ssd:Elements>{comps}</ssd:Elements>{f"<ssd:Connections>{conns}</ssd:Connections>" if conns else ""}'
           '</ssd:System></ssd:SystemStructureDescription>')
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for m in set(components.values()):
            z.write(fmus / f"{m}.fmu", f"resources/{m}.fmu")
    return path


def fmu_folder_with(fmus, dest, model: str, mutate):
    """A copy of the FMU folder ``fmus`` at ``dest`` whose ``model`` FMU has its entries
    passed through ``mutate(name, data)`` (None drops the entry)."""
    import shutil
    import zipfile

    shutil.copytree(fmus, dest)
    src = fmus / f"{model}.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest / f"{model}.fmu", "w") as zout:
        for item in zin.infolist():
            data = mutate(item.filename, zin.read(item.filename))
            if data is not None:
                zout.writestr(item, data)
    return dest


def no_binaries(name, data):
    return None if name.startswith("binaries/") else data


def broken_library(name, data):
    return b"\x7fELF garbage" if name.endswith(".so") else data


OUTSIDE = "../" * 12  # from any extraction folder up to the root
DIVERGING_CHAIN = ('name = "chain10"\n[formation]\nrobots = 10\ntopology = "chain"\n[run]\nstop = 2.0\n',
                   "f9.ctrl.gain.k4=1e200")  # a controller whose torque is not finite at its first step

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
    # a number of a TOML file is never a string (checks.real, checks.whole)
    "stop_string": ('[run]\nstop = "10"\n', "[run] stop: expected a number, got str '10'"),
    "onset_string": ('[[attack]]\nrobot = "f1"\ntype = "fdi"\nonset = "12"\n', "onset: expected a number, got str"),
    "offset_string": ('[[attack]]\nrobot = "f1"\ntype = "fdi"\nonset = 12\noffset = ["1.0", 0.25]\n',
                      "offset: expected a number, got str '1.0'"),
}

# campaign files with a string for a number: (file text, what the one line must say)
_CAMPAIGN = '[campaign]\nscenario = "attack_free"\nstop = 20.0\n'
BAD_CAMPAIGNS = {
    "calibration_runs_string": (_CAMPAIGN + '[calibration]\nruns = "8"\n', "[calibration] runs: expected an integer"),
    "calibration_stop_string": (_CAMPAIGN + '[calibration]\nstop = "380"\n', "[calibration] stop: expected a number"),
    "calibration_seed_string": (_CAMPAIGN + '[calibration]\nseed = "7"\n', "[calibration] seed: expected an integer"),
    "score_window_string": (_CAMPAIGN + '[score]\nwindow = "20"\n', "[score] window: expected an integer"),
    "campaign_stop_string": ('[campaign]\nscenario = "attack_free"\nstop = "20"\n', "[campaign] stop: expected a"),
    "attack_free_stop_string": (_CAMPAIGN + 'attack_free_stop = "150"\n', "[campaign] attack_free_stop: expected a"),
    "profile_string": (_CAMPAIGN + '[campaign.profile]\noffset = ["1.0", 0.25]\n', "profile] offset: expected"),
    "noise_string": (_CAMPAIGN + '[campaign.noise]\nx = "0.01"\n', "[campaign.noise] x: expected a"),
    "sweep_onset_string": (_CAMPAIGN + '[sweep]\nonset = ["13.0"]\n', "[sweep] onset: expected a number"),
    "sweep_range_string": (_CAMPAIGN + '[sweep]\nonset = {range = ["13.0", 17.0]}\n', "[sweep] onset: expected a"),
    "sweep_seed_string": (_CAMPAIGN + '[sweep]\nseed = ["1"]\n', "[sweep] seed: expected an integer"),
    "random_n_string": (_CAMPAIGN + '[random]\nn = "4"\n', "[random] n: expected an integer"),
    "random_span_string": (_CAMPAIGN + '[random]\nonset = [13.0, "14.0"]\n', "[random] onset: expected a number"),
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
DIVERGING_CHAIN = ('name = "chain10"\n[formation]\nrobots = 10\ntopology = "chain"\nmax_amplification = 1000\n'
                   '[run]\nstop = 2.0\n',
                   "f9.ctrl.gain.k4=1e200")  # a controller whose torque is not finite at its first step


def remote_ssp(path, fmus, remote: dict, name: str = "cart", model: str = "ReferenceCart"):
    """An .ssp at ``path`` of one component ``name`` (``model``'s FMU) served elsewhere: its
    ``org.formation-cosim.remote`` annotation has the attributes ``remote``."""
    import zipfile
    from xml.sax.saxutils import quoteattr

    attrs = " ".join(f"{k}={quoteattr(str(v))}" for k, v in remote.items())
    ssd = (f'<ssd:SystemStructureDescription {SSD_NS} xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" '
           f'version="1.0" name="s"><ssd:System name="s"><ssd:Elements><ssd:Component name="{name}" '
           f'source="resources/{model}.fmu"><ssd:Annotations><ssc:Annotation type="org.formation-cosim.remote">'
           f'<remote {attrs}/></ssc:Annotation></ssd:Annotations></ssd:Component></ssd:Elements></ssd:System>'
           '</ssd:SystemStructureDescription>')
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmus / f"{model}.fmu", f"resources/{model}.fmu")
    return path


# remotes of an SSP that name a file out of bounds: case -> (annotation, the option the one line names)
ZENOH = {"transport": "zenoh", "connect": "tcp/127.0.0.1:9", "start_timeout": "2.0", "timeout": "1.0"}
CAN = {"transport": "can", "interface": "virtual", "channel": "paths", "start_timeout": "2.0"}
BAD_PATHS = {
    "zenoh log= absolute": ({**ZENOH, "log": "{victim}"}, "remote annotation log"),
    "zenoh log= ../../": ({**ZENOH, "log": "../../victim.txt"}, "remote annotation log"),
    "zenoh log= the run's results.csv": ({**ZENOH, "log": "results.csv"}, "remote annotation log"),
    "CAN record= absolute": ({**CAN, "record": "{victim}"}, "remote annotation record"),
    "CAN record= ../": ({**CAN, "record": "../victim.log"}, "remote annotation record"),
    "zenoh config= outside the SSP's folder": ({**ZENOH, "config": "{outside}"}, "remote annotation config"),
    "zenoh config= a symlink out of the folder": ({**ZENOH, "config": "link.json5"}, "remote annotation config"),
    "CAN replay= ../": ({**CAN, "replay": "../victim.log"}, "remote annotation replay"),
}


def bad_path_files(work, fmus) -> dict:
    """The SSPs of :data:`BAD_PATHS` in ``work/ssp`` (with ``link.json5`` there, a symlink to a
    file outside), the victim ``work/victim.txt`` and a campaign on the first: case -> SSP."""
    import os

    folder = work / "ssp"
    folder.mkdir(parents=True, exist_ok=True)
    victim, outside = work / "victim.txt", work / "outside.json5"
    victim.write_text("mine\n")
    outside.write_text("{}\n")
    if not (folder / "link.json5").is_symlink():
        os.symlink(outside, folder / "link.json5")
    out = {}
    for i, (case, (remote, _)) in enumerate(BAD_PATHS.items()):
        remote = {k: v.format(victim=victim, outside=outside) for k, v in remote.items()}
        out[case] = remote_ssp(folder / f"bad{i}.ssp", fmus, remote)
    return out

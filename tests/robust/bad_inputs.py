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

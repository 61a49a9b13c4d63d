"""The files a run writes besides its results: those its remotes' options name (an option
checked by ``checks.written_path``: a Zenoh ``log``, a CAN ``record``), placed in the run's
output folder by the rule of :mod:`cosim_core.checks` (:func:`~cosim_core.checks.written_inside`),
and the list ``formation validate`` prints.

The run's output folder is the folder of the run's results: ``<--out>/<scenario>`` of
``formation run`` (the files go into its staging folder and are published with the results),
``out`` of :func:`orchestrator.run.runner.run`; without one (:func:`~orchestrator.run.runner.run_in_memory`,
``formation_cosim.run`` without ``out``) the current directory. A campaign's runs are kept in
memory and write no file of their own: a remote of its scenario that would is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from cosim_core import checks
from cosim_core.errors import ResultsError, ScenarioError
from cosim_core.transports import written

# what a run writes into its output folder itself: no remote's file may take these names
RUN_FILES = {"results.csv": "the results; with --format parquet or mcap, their journal during the run",
             "results.parquet": "the results, --format parquet", "results.mcap": "the results, --format mcap",
             "metadata.json": "what ran, from which files and versions", "summary.json": "the run's summary",
             "figures": "the figures, unless --no-figures",
             "report.md": "the report (formation_cosim.run's folder)", "report.html": "the report, one page"}


@dataclass(frozen=True)
class RunFolder:
    """Where a run's files go: ``make()`` gives the folder (made when first needed: a run whose
    remotes write nothing makes none here), ``shown`` names it in messages."""

    shown: str
    make: Callable[[], Path]


def here() -> RunFolder:
    """A run without an output folder of its own: the current directory."""
    return RunFolder("the current directory", Path.cwd)


@dataclass(frozen=True)
class Written:
    component: str
    option: str
    path: str  # as named: relative to the run's output folder (absolute: set from Python)
    where: str  # the user's file and the option, for messages


def _where(sc, system, comp: str, key: str) -> str:
    if key in sc.remote.get(comp, {}):
        return f'{sc.path}: [remote."{comp}"] {key}'
    file = system.annotations.get("file") if system is not None else None
    return f"{file}: component '{comp}' remote annotation {key}" if file else f"component '{comp}' remote {key}"


def written_files(sc, system=None) -> list[Written]:
    """Every file the remotes of ``sc`` (its ``[remote.*]`` tables over the annotations of
    ``system``) write; refused with one line: two that write one file, one that takes a name of
    the run's own (:data:`RUN_FILES`), and any path out of the output folder."""
    tables = {n: dict(s.remote) for n, s in (system.components.items() if system is not None else ()) if s.remote}
    for comp, spec in sc.remote.items():
        tables[comp] = {**tables.get(comp, {}), **spec}
    out, seen = [], {}
    for comp, table in tables.items():
        for key, value in written(table).items():
            where = _where(sc, system, comp, key)
            if not Path(value).is_absolute():
                rel = checks.written_inside(value, None, where)
                own = rel.parts[0]
                if own in RUN_FILES:
                    raise ScenarioError(f"{where}: {value!r} is the run's own {own} ({RUN_FILES[own]}); name "
                                        f"another file")
                if rel in seen:
                    raise ScenarioError(f"{where}: {value!r} is written by {seen[rel]} too; give each its own file")
                seen[rel] = f"component '{comp}' ({key})"
            out.append(Written(comp, key, value, where))
    return out


def place_files(sc, system, folder: RunFolder | None = None) -> list[Written]:
    """The remotes' files of ``system`` (prepared) placed in ``folder`` (default: :func:`here`):
    each relative path made absolute inside it (its folders made), after the rule; an absolute
    one (set from Python: a file's are refused on load) is left as it is."""
    folder = folder or here()
    files = [f for f in written_files(sc, system) if not Path(f.path).is_absolute()]
    root = folder.make() if files else None
    for f in files:
        full = checks.written_inside(f.path, root, f.where, ScenarioError, folder.shown)
        try:
            full.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ResultsError(f"{f.where}: {f.path!r}: cannot make its folder in {folder.shown} "
                               f"({exc.strerror or exc})") from None
        spec = system.components[f.component]
        spec.remote = {**spec.remote, f.option: str(full)}
    return files


def refuse_in_campaign(sc, where: str) -> None:
    """A campaign's runs are kept in memory: a remote of its scenario ``sc`` that writes a file is
    refused with one line (and any path of its system file, by the rule, as it is read)."""
    from cosim_core.ssp import read_ssp

    files = written_files(sc, read_ssp(sc.system)[0] if sc.system is not None else None)
    if files:
        f = files[0]
        raise ScenarioError(f"{f.where}: {f.path!r}: the runs of a campaign ({where}) are kept in memory and write "
                            f"no file of their own; run the scenario alone (formation run) for its {f.option} file")


def listing(sc, system, out: str = "out") -> list[tuple[str, str]]:
    """(path, what) of every file a run of ``sc`` into ``--out out`` writes."""
    folder = Path(out) / sc.name
    fmt = sc.run.format
    own = [f"results.{fmt}", "metadata.json", "summary.json", "figures"]
    files = [(str(folder / n) + ("/" if n == "figures" else ""), RUN_FILES[n]) for n in own]
    files += [(str(folder / f.path) if not Path(f.path).is_absolute() else f.path,
               f"{f.option} of remote {f.component}") for f in written_files(sc, system)]
    return [*files, (str(Path(out) / "report.md"), "the report of every run in the folder")]


class Staged:
    """A run's staging folder (:func:`cosim_core.results.staging_dir` of its output folder),
    made on first use: when a remote's file is placed (before the master is made), else when
    the results are; ``folder`` is it as the run's :class:`RunFolder`, named as the user's."""

    def __init__(self, out_dir):
        self.out_dir, self.path = Path(out_dir), None

    def __call__(self) -> Path:
        if self.path is None:
            from cosim_core.results import staging_dir

            self.path = staging_dir(self.out_dir)
        return self.path

    @property
    def folder(self) -> RunFolder:
        return RunFolder(str(self.out_dir), self)

    def discard(self) -> None:
        if self.path is not None:
            from cosim_core.results import discard

            discard(self.path)

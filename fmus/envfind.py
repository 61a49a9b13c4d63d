"""How an FMU of this project finds the Python packages it needs (numpy).

An FMU's Python runs in its host's interpreter: in a Python host (fmpy) the host's own
environment, in a C/C++ host the interpreter that pythonfmu's library starts from the
libpython it is linked to (its ``sys.path`` is that installation's, not a virtual
environment's). Before the FMU imports anything beyond the standard library, this module
makes numpy importable by one documented rule, tried in order:

1. the interpreter already imports them: nothing is changed;
2. ``FORMATION_PYTHON_ENV`` is set: the site-packages of that Python environment (a venv or an
   installation prefix, in any of the layouts of :func:`site_dirs`) are added, and only those;
3. the environment the FMU was built in, if the build recorded it (``build-fmus
   --record-env``: ``resources/python_env.json`` with its prefix, its site-packages and the
   folder numpy was imported from), when it exists on this machine and has the running
   interpreter's ``major.minor``.

Nothing found: :class:`EnvironmentNotFound` with one message that says what was looked for and
where; pythonfmu's ``fmi2Instantiate`` then returns NULL and logs that message (with
``fmi2Fatal``, pythonfmu's status for a failed instantiation). Only the standard library is
used here: this runs before numpy can be imported.
"""

from __future__ import annotations

import importlib.util
import json
import os
import site
import sys
import sysconfig

NEEDED = ("numpy",)  # pythonfmu's Python package is bundled in every FMU's resources
ENV_VAR = "FORMATION_PYTHON_ENV"
RECORD = "python_env.json"


class EnvironmentNotFound(ImportError):
    """No Python environment with the FMU's packages was found by the rule of this module."""


def _missing() -> list[str]:
    importlib.invalidate_caches()
    return [m for m in NEEDED if m not in sys.modules and importlib.util.find_spec(m) is None]


# Where installations put site-packages, beside what this interpreter's sysconfig says: a venv,
# pyenv, conda and python.org builds (posix_prefix), Debian's /usr/local and /usr
# (posix_local, deb_system; Debian's default scheme is posix_local even for a venv's prefix),
# lib64 (Fedora's platlib). {v} is major.minor.
LAYOUTS = ("lib/python{v}/site-packages", "local/lib/python{v}/dist-packages", "lib/python3/dist-packages",
           "lib64/python{v}/site-packages")
SCHEMES = ("venv", "posix_prefix", "posix_local", "deb_system")


def site_dirs(prefix: str) -> list[str]:
    """The site-packages folders of the Python environment at ``prefix`` that exist, under
    this interpreter's default scheme, the :data:`SCHEMES` it knows and the :data:`LAYOUTS`."""
    keys = {"base": prefix, "platbase": prefix, "installed_base": prefix, "installed_platbase": prefix}
    names = sysconfig.get_scheme_names()
    dirs = [sysconfig.get_path(k, scheme, vars=keys) for scheme in (sysconfig.get_default_scheme(), *SCHEMES)
            if scheme in names for k in ("purelib", "platlib")]
    v = f"{sys.version_info[0]}.{sys.version_info[1]}"
    dirs += [os.path.join(prefix, layout.format(v=v)) for layout in LAYOUTS]
    # Debian's unversioned lib/python3/dist-packages only in a prefix of this major.minor
    mine = os.path.isdir(os.path.join(prefix, "lib", f"python{v}"))
    out, seen = [], set()
    for d in (os.path.normpath(d) for d in dirs if d):
        real = os.path.realpath(d)  # a venv's lib64 -> lib is one folder (its .pth files once)
        if os.path.isdir(d) and real not in seen and (mine or "/python3/" not in d.replace(os.sep, "/") + "/"):
            seen.add(real)
            out.append(d)
    return out


def record() -> dict:
    """What the build records about its own environment (written into the FMU's resources)."""
    found = []
    for mod in NEEDED:
        spec = importlib.util.find_spec(mod)
        if spec is not None and spec.origin:
            found.append(os.path.dirname(os.path.dirname(spec.origin)))
    dirs = site_dirs(sys.prefix) + [d for d in found if d not in site_dirs(sys.prefix)]
    return {"version": f"{sys.version_info[0]}.{sys.version_info[1]}", "prefix": sys.prefix, "site": dirs}


def _add(dirs: list[str]) -> None:
    for d in dirs:
        if d not in sys.path:
            site.addsitedir(d)  # .pth files too (editable installs)


def _try(dirs: list[str]) -> list[str]:
    """Add ``dirs`` to the path; the packages still missing (the path is restored if any)."""
    saved = list(sys.path)
    _add(dirs)
    missing = _missing()
    if missing:
        sys.path[:] = saved
    return missing


def ensure(resources: str) -> str:
    """Make numpy importable by the rule of this module; returns which step of
    the rule found them ('interpreter', the variable's name or 'build environment')."""
    missing = _missing()
    if not missing:
        return "interpreter"
    here = (f"Python {sys.version.split()[0]} at {sys.prefix} ({sys.executable or 'embedded'}) "
            f"does not import {', '.join(missing)}")
    env = os.environ.get(ENV_VAR)
    if env:
        dirs = site_dirs(env)
        if not dirs:
            raise EnvironmentNotFound(f"{here}; {ENV_VAR}={env} has no site-packages folder for "
                                      f"Python {sys.version_info[0]}.{sys.version_info[1]}")
        still = _try(dirs)
        if still:
            raise EnvironmentNotFound(f"{here}; {ENV_VAR}={env}: {', '.join(still)} not in {', '.join(dirs)}")
        return ENV_VAR
    looked = [f"{ENV_VAR} is not set"]
    path = os.path.join(resources, RECORD)
    try:
        with open(path, encoding="utf-8") as f:
            rec = json.load(f)
        version, prefix, dirs = str(rec["version"]), str(rec["prefix"]), [str(d) for d in rec["site"]]
    except FileNotFoundError:
        looked.append("the FMU records no build environment (built without --record-env)")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        looked.append(f"no usable build record {path} ({exc})")
    else:
        mine = f"{sys.version_info[0]}.{sys.version_info[1]}"
        there = [d for d in dirs if os.path.isdir(d)]
        if version != mine:
            looked.append(f"the build environment {prefix} is Python {version}, this is {mine}")
        elif not there:
            looked.append(f"the build environment's folders do not exist here ({', '.join(dirs)})")
        else:
            still = _try(there)
            if not still:
                return "build environment"
            looked.append(f"the build environment {prefix} lacks {', '.join(still)} in {', '.join(there)}")
    raise EnvironmentNotFound(f"{here}; {'; '.join(looked)}: set {ENV_VAR} to the prefix of a Python "
                              f"{sys.version_info[0]}.{sys.version_info[1]} environment that has "
                              f"{', '.join(NEEDED)} (docs/tutorial/another-tool.md)")

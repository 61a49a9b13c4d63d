import pytest


@pytest.fixture(scope="session")
def c_fmus(tmp_path_factory):
    """The C FMUs of tests/generic/c_fmus, compiled once per session."""
    from tests.generic.cfmus import build_all

    return build_all(tmp_path_factory.mktemp("c_fmus"))


@pytest.fixture(scope="session")
def ref_fmus(tmp_path_factory):
    """The FMI 3.0 Reference FMUs (tests/generic/reference_fmus), built once per session."""
    from tests.generic.reffmus import build_all

    return build_all(tmp_path_factory.mktemp("ref_fmus"))

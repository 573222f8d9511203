"""Fixtures of the application-layer tests."""
import pytest


@pytest.fixture
def mpsfem(capsys):
    """``mpsfem(*argv) -> (exit code, stdout, stderr)``: the command line, run in this process."""
    from mpsfem import cli

    def run(*argv):
        rc = cli.main([str(a) for a in argv])
        out = capsys.readouterr()
        return rc, out.out, out.err

    return run

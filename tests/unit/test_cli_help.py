"""`actionpriors --help` names the prior uses and defaults without importing the learner;
these are the learner's and the protocol's own values, and the package imports lazily."""

from actionpriors import cli
from actionpriors.experiments import protocol
from actionpriors.prior_use import PRIOR_USES


def test_the_help_names_the_learners_prior_uses_and_the_protocols_defaults() -> None:
    assert cli.PRIOR_USES == PRIOR_USES
    assert cli.PRIOR_USE == protocol.PRIOR_USE
    assert cli.PSEUDOCOUNT_TOTAL == protocol.PSEUDOCOUNT_TOTAL


def test_every_public_name_of_the_package_imports_lazily_from_its_home() -> None:
    """`import actionpriors` loads no submodule until a name is used (the CLI starts at once);
    each name in `__all__` then comes from the module it lives in."""
    import importlib
    import subprocess
    import sys

    import actionpriors

    assert set(actionpriors.__all__) == set(actionpriors._HOMES) <= set(dir(actionpriors))  # completion
    for name in actionpriors.__all__:
        assert getattr(actionpriors, name) is getattr(
            importlib.import_module(actionpriors._HOMES[name]), name
        )
    loaded = subprocess.run(
        [
            sys.executable,
            "-c",
            "import actionpriors, sys; print('numpy' in sys.modules, 'httpx' in sys.modules)",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert loaded.stdout.split() == ["False", "False"]

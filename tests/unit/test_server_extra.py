"""Without the server extra, the pieces that need it (the embedded store, the experiments,
their command line and the `priorstore` command) say in one line which extra to install."""

import subprocess
import sys

from actionpriors.extras import INSTALL, SERVER_MODULES, missing_server_modules

#: Run first in each child: the server extra's modules, as if they were not installed.
WITHOUT_SERVER = f"import sys; sys.modules.update(dict.fromkeys({SERVER_MODULES!r})); "


def run(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", WITHOUT_SERVER + code], capture_output=True, text=True)


def test_the_full_install_has_every_module_of_the_server_extra() -> None:
    assert missing_server_modules() == []
    assert "sqlalchemy" in SERVER_MODULES and INSTALL == "pip install 'action-priors[server]'"


def test_the_command_line_names_the_extra_in_one_line() -> None:
    done = run(
        "sys.argv = ['actionpriors', 'experiment', 'list']; from actionpriors.__main__ import main; main()"
    )
    assert done.returncode == 2 and done.stdout == ""
    missing = ", ".join(SERVER_MODULES)
    assert done.stderr.splitlines() == [
        f"error: the actionpriors command needs the server extra: {INSTALL} (missing: {missing})"
    ]


def test_the_embedded_store_and_the_experiments_refuse_with_the_extra_named() -> None:
    for code in (
        "from actionpriors.embedded import embedded_store\nwith embedded_store(): pass",
        "import actionpriors.experiments.lattice",
    ):
        done = run(code)
        assert done.returncode == 1
        last = done.stderr.strip().splitlines()[-1]
        assert last.startswith("actionpriors.extras.MissingServerExtraError: ") and INSTALL in last, (
            done.stderr
        )


def test_the_sdk_and_the_learner_need_no_server_extra() -> None:
    code = (
        "import actionpriors.client, actionpriors.learner, actionpriors.remote, actionpriors.envs, "
        "actionpriors.lifelong_loop; print('ok')"
    )
    done = run(code)
    assert done.returncode == 0 and done.stdout == "ok\n", done.stderr


def test_the_priorstore_command_names_the_extra_in_one_line() -> None:
    done = run("sys.argv = ['priorstore', 'serve']; from priorstore.__main__ import main; main()")
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [
        f"error: priorstore needs the server extra: {INSTALL} "
        "(missing: typer, pydantic_settings, sqlalchemy, alembic, fastapi, uvicorn)"
    ]

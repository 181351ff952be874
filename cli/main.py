"""The ``calib`` command: a thin typer layer over the calib library.

Each sub-command module holds one typer app or command; heavy imports (torch, casadi, fmpy)
happen inside the command functions so that ``calib --help`` stays fast.
"""

from __future__ import annotations

import importlib
import inspect

import typer

app = typer.Typer(
    name="calib",
    help=(
        "Calibrate controller hyperparameters of FMU plants with Meta-GLIS: build a meta-dataset "
        "over a plant family, learn a low-dimensional latent space of good hyperparameters, and "
        "tune a new plant in a few experiments, with a distribution-free guarantee."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# (module, attribute, name): a module contributes either a sub-app (group) or one command.
_COMMANDS = [
    ("calib_cli.dataset", "app", "dataset"),
    ("calib_cli.train", "train", "train"),
    ("calib_cli.calibrate", "calibrate", "calibrate"),
    ("calib_cli.session", "ask", "ask"),
    ("calib_cli.session", "tell", "tell"),
    ("calib_cli.session", "status", "status"),
    ("calib_cli.validate", "validate", "validate"),
    ("calib_cli.report", "report", "report"),
    ("calib_cli.fmu", "app", "fmu"),
    ("calib_cli.simulate", "simulate", "simulate"),
    ("calib_cli.timing", "app", "timing"),
    ("calib_cli.benchmark", "app", "benchmark"),
    ("calib_cli.demo", "demo", "demo"),
]


def _prose(doc: str | None) -> str | None:
    """A docstring's paragraphs as single lines: typer's rich help keeps the source's line breaks,
    which at another terminal width break sentences mid-line."""
    if not doc:
        return doc
    return "\n\n".join(" ".join(p.split()) for p in inspect.cleandoc(doc).split("\n\n"))


def _reflow(group: typer.Typer) -> None:
    for info in group.registered_commands:
        info.help = _prose(info.help or inspect.getdoc(info.callback))
    for sub in group.registered_groups:
        _reflow(sub.typer_instance)


def _register() -> None:
    for module_name, attr, name in _COMMANDS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # command not built yet
            raise
        obj = getattr(module, attr)
        if isinstance(obj, typer.Typer):
            app.add_typer(obj, name=name)
        else:
            app.command(name=name)(obj)
    _reflow(app)


_register()


@app.callback(invoke_without_command=True)
def _root(
    version: bool = typer.Option(False, "--version", help="Print calib's version and exit.", is_eager=True),
) -> None:
    if version:
        import calib

        typer.echo(f"calib {calib.__version__}")
        raise typer.Exit()


def main() -> None:
    app()


if __name__ == "__main__":
    main()

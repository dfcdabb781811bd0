"""The commands of ``wbik`` that need the whole service installed (the IK core, pinocchio, MCAP).

Each module defines ``add_parser(subparsers)``, which registers its subcommand and sets ``func``
to a callable taking the parsed arguments and returning an exit code. The ``wbik`` entry point
(``wbik_client.cli``) registers them next to the client's own commands.
"""

import importlib.util

# What every one of the service's commands stands on (the modules the service imports when it starts;
# the rest of pyproject.toml's `server` extra is imported where it is used), found without importing
# it: numpy, pinocchio and the QP solvers take a second to import, which a command that reads a log
# should not pay.
NEEDS = ("numpy", "scipy", "pinocchio", "qpsolvers", "daqp", "mcap", "mcap_protobuf", "foxglove_schemas_protobuf")


def require() -> None:
    """A ``ModuleNotFoundError`` naming the first of :data:`NEEDS` not installed here, before any
    command is registered."""
    for name in NEEDS:
        if importlib.util.find_spec(name) is None:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)

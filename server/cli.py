"""Entry point of the ``slam`` console script: slamcore's commands plus ``slam serve``."""

from __future__ import annotations

from slamcore.cli import app


def _register_server_commands() -> None:
    from server import commands

    commands.register(app)


def main() -> None:
    _register_server_commands()
    app()


if __name__ == "__main__":
    main()

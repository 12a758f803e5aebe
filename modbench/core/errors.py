"""Errors that the CLI turns into one clear line and exit code 2."""


class ModbenchError(Exception):
    """A user-facing error: the message says what was wrong and how to fix it."""


class SpecError(ModbenchError):
    """A task or module specification is inconsistent."""


class UnknownNameError(ModbenchError):
    """An unknown task, agent, module or option was asked for."""

    def __init__(self, kind: str, name: str, choices: list[str]) -> None:
        shown = ", ".join(choices) if choices else "(none registered)"
        super().__init__(f"unknown {kind} {name!r}; choose one of: {shown}")
        self.kind = kind
        self.name = name
        self.choices = choices

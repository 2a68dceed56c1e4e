"""Exceptions that the CLI turns into one line and an exit code."""


class UserError(Exception):
    """Bad input from a person (file, field, value). The CLI prints it and exits 2."""


class ScenarioError(UserError):
    """A scenario that fails validation; the message names the source and the field path."""


class LogError(UserError):
    """A log file that is missing, empty, corrupt or not written by ioc-mujoco."""

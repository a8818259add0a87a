"""The user-error type: a bad scenario file, override, CLI value or vehicle file."""


class ScenarioError(ValueError):
    """A scenario file, override or CLI value is invalid. The message is one line."""

"""The user-error types: a bad scenario file, override, CLI value, vehicle file or
user class (exit 2, one line), and a user's code that raised during a run (the
run ends with status `error`)."""


def one_line(exc: BaseException) -> str:
    """'TypeName: message' of an exception, its message on one line (a user's
    exception may span lines; the CLI's errors are one line)."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class ScenarioError(ValueError):
    """A scenario file, override or CLI value is invalid. The message is one line."""


class UserClassError(ScenarioError):
    """A user's planner or controller class cannot be used: it cannot be imported
    or built, or it returned the wrong shape, NaN or a value out of range."""


class UserCodeError(Exception):
    """A user's planner or controller raised during a run.

    The runner stops at `iteration`, keeps the record of the iterations
    completed (as for Ctrl-C) and reports status `error` with the message.
    """

    def __init__(self, role: str, name: str, iteration: int, exc: BaseException):
        self.role, self.name, self.iteration = role, name, iteration
        self.message = one_line(exc)
        super().__init__(f"{role} {name} raised at iteration {iteration}: {self.message}")

    def status(self, completed: int) -> dict:
        """The run's status keys."""
        return {
            "status": "error",
            "iteration": self.iteration,
            "iterations_completed": completed,
            "error": f"{self.role} {self.name}: {self.message}",
        }

"""Errors raised by the dsn_core package.

Every error names what is wrong, so that a command-line front end can print it as one line
(exit status 2) without a traceback.
"""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import sys
from typing import TextIO
import warnings


class DsnCoreError(Exception):
    """Base class of every error raised on purpose by dsn_core."""


class ScenarioError(DsnCoreError, ValueError):
    """A scenario file (or a scenario dictionary) is invalid.

    Parameters
    ----------
    field
        Dotted path of the offending field, e.g. ``tasks[1].radius``.
    problem
        What is wrong with it, in words.
    source
        The file the scenario came from, if any.
    """

    def __init__(self, field: str, problem: str, *, source: str | None = None) -> None:
        self.field = field
        self.problem = problem
        self.source = source
        where = f'{source}: ' if source else ''
        msg = f'{where}{field}: {problem}'
        super().__init__(msg)


class DesignError(ScenarioError):
    """Gains cannot be designed as requested (poles not placeable, not detectable, ...)."""


class SimulationError(DsnCoreError, RuntimeError):
    """A simulation was asked for something it cannot do (e.g. a bag that does not match)."""


class FieldError(DsnCoreError, ValueError):
    """A bad value of one named option or parameter; the message is ``field: problem``.

    Parameters
    ----------
    field
        The offending parameter, e.g. ``probability``.
    problem
        What is wrong with it, in words.
    """

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        msg = f'{field}: {problem}'
        super().__init__(msg)


class LossModelError(FieldError):
    """A message-loss model was given a bad value (a probability outside [0, 1), ...)."""


class ReconfigurationError(DsnCoreError):
    """The survivors of a crash cannot carry on (not connected, not collectively detectable,
    nobody left): the mission must stop, with this reason."""


class RunFilesError(DsnCoreError, ValueError):
    """A run directory lacks a file a command needs, or holds one that does not fit the run
    (e.g. the loss figures asked for without a ``receipts.npz``)."""


class DsnCoreWarning(UserWarning):
    """Base class of every warning issued on purpose by dsn_core (``dsn-nav`` prints each as
    one line ``dsn-nav: warning: ...``)."""


@contextlib.contextmanager
def one_line_warnings(prefix: str) -> Iterator[None]:
    """Within the block, a :class:`DsnCoreWarning` prints once per text as one line
    ``PREFIX warning: MESSAGE`` on stderr (no source line, no repeat: a scenario loaded twice
    warns once); any other warning is shown as before. The filters and ``showwarning`` are
    restored on exit."""
    with warnings.catch_warnings():
        shown = warnings.showwarning

        def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                 file: TextIO | None = None, line: str | None = None) -> None:
            if issubclass(category, DsnCoreWarning):
                print(f'{prefix}warning: {message}', file=sys.stderr)
            else:
                shown(message, category, filename, lineno, file, line)
        warnings.showwarning = show
        warnings.filterwarnings('once', category=DsnCoreWarning)
        yield


class UnstableErrorSystemWarning(DsnCoreWarning):
    """A task network's error system ``Psi`` (SPEC 5.2) is not Schur stable at its configured
    ``L``: the estimates diverge and the tight bounds grow without limit, so no trigger fires.

    Attributes
    ----------
    network
        The network's name.
    L
        Its configured rounds per step.
    spectral_radius
        ``rho(Psi)`` at that ``L``.
    smallest_stable_L
        The smallest ``L`` in ``1..L_max`` with ``rho(Psi) < 1`` (``None``: none up to
        ``L_max``, or not searched).
    L_max
        The end of the search (0: not searched, the network is too large to search on
        loading; see :data:`dsn_core.stability.LOAD_SEARCH_MAX_DIM`).
    """

    def __init__(self, message: str, *, network: str, L: int, spectral_radius: float,
                 smallest_stable_L: int | None, L_max: int) -> None:
        super().__init__(message)
        self.network = network
        self.L = L
        self.spectral_radius = spectral_radius
        self.smallest_stable_L = smallest_stable_L
        self.L_max = L_max


class GenerateError(FieldError):
    """A scenario cannot be generated as asked (:mod:`dsn_core.generate`); ``field`` is the
    offending option, e.g. ``sensors``."""

"""Checks on the files a command reads: a bad file is refused with its name and what is
wrong (``BadFile``), before anything is written."""

from __future__ import annotations

import contextlib
import os

import h5py

from ..physics.wall_models import wall_model


DAMAGE = (OSError, KeyError, RuntimeError, TypeError, ValueError)
"""What h5py raises on a damaged file: a truncated dataset, a broken heap, a datatype
where a dataset should be, a missing key."""


SHEAR_ACCUMULATORS = ("shear_force", "shear_impulse")
"""The ``State`` leaves that record a wall-shear law's force: checkpoints and sweep files
written before the leaves existed lack them."""


class FileNote(UserWarning):
    """How an input file was used, in one line the user should see (``sphks: note: ...``)."""


class BadFile(ValueError):
    """An input file cannot be used; ``path`` names it, the message says why."""

    def __init__(self, path: str, reason: str):
        self.path, self.reason = path, reason
        super().__init__(f"{path}: {reason}")


def open_hdf5(path: str, what: str) -> h5py.File:
    """``path`` opened read-only, or ``BadFile`` saying it is missing, not HDF5 or damaged
    (``what``: what the command expects, e.g. "an sphks run file")."""
    if not os.path.exists(path):
        raise BadFile(path, f"no such file (expected {what})")
    if not os.path.isfile(path):
        raise BadFile(path, f"is not a file (expected {what})")
    try:
        if not h5py.is_hdf5(path):
            raise BadFile(path, f"is not an HDF5 file (expected {what})")
        return h5py.File(path, "r")
    except BadFile:
        raise
    except DAMAGE as err:
        raise BadFile(path, f"is damaged or truncated ({_short(err)})") from None


@contextlib.contextmanager
def reading(path: str, what: str, format_name: str | None = None,
            required: tuple[str, ...] = ()):
    """``with reading(path, what, "sphks-run", ("snapshots/position",)) as f:`` the open
    file, checked for its ``format`` attribute and the datasets or groups ``required``;
    a read that fails inside the block (a truncated dataset, a missing key) becomes
    ``BadFile`` too."""
    f = open_hdf5(path, what)
    try:
        with f:
            if format_name is not None:
                found = f.attrs.get("format")
                if found != format_name:
                    kind = f"an {found!r} file" if found else "not an sphks file"
                    raise BadFile(path, f"is {kind}; expected {what}")
            missing = [name for name in required if name not in f]
            if missing:
                raise BadFile(path, f"lacks /{', /'.join(missing)} (expected {what}: the file "
                              "is incomplete or from another program)")
            yield f
    except BadFile:
        raise
    except DAMAGE as err:
        raise BadFile(path, f"cannot be read as {what} ({_short(err)})") from None


def absent_accumulators(path: str, state: h5py.Group, wall: str, remedy: str) -> tuple[str, ...]:
    """The ``SHEAR_ACCUMULATORS`` the stored ``State`` group ``state`` of ``path`` lacks
    (written before ``State`` had them; () when it has them), to be resumed at zero: exact
    for a wall model ``wall`` without a shear law, whose accumulators are zero at every step.
    ``BadFile`` (saying ``remedy``) for a wall with one: its shear impulse up to the time the
    file was written is lost, and ``sphks analyze`` takes the law's stress from the impulse's
    change over a window, wrong for a window reaching back before the resume."""
    absent = tuple(name for name in SHEAR_ACCUMULATORS if name not in state)
    if absent and wall_model(wall).shear_law:
        names = ", ".join(f"{state.name}/{name}" for name in absent)
        raise BadFile(path, f"lacks {names} (written before sphks recorded a wall-shear law's "
                      f"force): the \"{wall}\" wall's shear impulse up to then is lost, and "
                      "sphks analyze would misreport wall_law_shear_stress over a window "
                      f"reaching back before it; {remedy}")
    return absent


def absent_note(path: str, absent: tuple[str, ...], wall: str) -> str:
    """The one-line note of a resume with ``absent`` accumulators at zero."""
    return (f"{path} predates State.{' and State.'.join(absent)}: resumed with them at zero, "
            f"exact for the \"{wall}\" wall (it has no shear law)")


def capacities_note(path: str) -> str:
    """The one-line note of a calibration progress file written before the progress held
    the batch runners' neighbour-list capacities: it resumes with lists allocated afresh."""
    return (f"{path} predates the saved neighbour-list capacities: the resumed calibration "
            "allocates its batches' lists afresh, so its numbers may differ from an "
            "uninterrupted run's in the last digits (round-off)")


def devices_note(path: str, saved: int, now: int) -> str:
    """The one-line note of a calibration resumed on another number of host devices than
    it ran on: the batches' members are split otherwise, the compiled programs differ, and
    the round-off that follows grows in a chaotic flow."""
    return (f"{path} was run with its batches split over {saved} host device"
            f"{'s' * (saved != 1)}, this run has {now}: the resumed calibration's numbers may "
            f"differ from an uninterrupted run's beyond the last digits (round-off grown by the "
            f"flow); for the same answer resume with run.cores = {saved} on a machine with as "
            "many cores")


def _short(err: BaseException) -> str:
    return str(err).splitlines()[0][:200] if str(err) else type(err).__name__

"""Output paths: the files a command derives from its output, and the checks made on every
output location before any work starts.

A derived file (``STEM.ckpt.h5``, ``STEM.csv``, ``STEM_profile.png``, ...) takes the
output's own stem in the output's own folder: ``-o my.dir/out`` gives ``my.dir/out.ckpt.h5``.
"""

from __future__ import annotations

import os


class OutputError(ValueError):
    """An output location cannot be written; ``flag`` names the option it came from."""

    def __init__(self, flag: str, path: str, reason: str):
        self.flag, self.path, self.reason = flag, path, reason
        super().__init__(f"{flag} = {path!r}: {reason}")


def stem(path: str) -> str:
    """``path`` without its extension; only the file name's last suffix is cut
    (``my.dir/out`` stays ``my.dir/out``, ``runs/a.h5`` becomes ``runs/a``)."""
    folder, name = os.path.split(path)
    root, _ = os.path.splitext(name)
    return os.path.join(folder, root or name)


def derived(path: str, suffix: str) -> str:
    """The file ``STEM + suffix`` beside ``path`` (suffix such as ".ckpt.h5", "_profile.png")."""
    return stem(path) + suffix


# the files a command derives from the file it reads (analyze, plot, export) or from the
# output it is given (sweep), as suffixes of that file's stem (a calibration's:
# ``calibration.report.report_paths``; plot --pdf adds each PNG's PDF)
DERIVED_FILES = {
    "analyze": (".csv",),                        # and an /analysis group in RUN.h5
    "plot": ("_profile.png", "_snapshot.png"),   # of a run file
    "plot sweep": ("_fig9.png", "_fig10.png"),   # of a sweep file: the study's figures 9, 10
    "export": (".xdmf",),                        # --format xdmf (vtk: the folder RUN_vtk/)
    "sweep": (".h5", ".csv"),
}


def derived_files(command: str, path: str) -> list[str]:
    """The files ``command`` (a key of ``DERIVED_FILES``) derives from ``path``."""
    return [derived(path, suffix) for suffix in DERIVED_FILES[command]]


def _same(a: str, b: str) -> bool:
    if os.path.exists(a) and os.path.exists(b):
        return os.path.samefile(a, b)
    return os.path.abspath(a) == os.path.abspath(b)


def _first_existing_folder(path: str) -> str:
    folder = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(folder):
        folder = os.path.dirname(folder)
    return folder


def check_given_output(flag: str, path: str) -> None:
    """Raise ``OutputError`` for an output location that is empty or a folder (an existing
    one, or a path ending in a separator), as ``check_output`` does: also for the output a
    command derives its files from (``calibrate -o DIR`` would write ``DIR.h5`` beside the
    folder, ``sweep -o DIR`` ``DIR.h5`` and ``DIR.csv``)."""
    if not path or not path.strip():
        raise OutputError(flag, path, "an empty path; give a file name")
    if path.endswith(os.sep) or os.path.isdir(path):
        raise OutputError(flag, path, "is a folder; give a file path")


def resumed_output(resume: str | None, output: str | None, configured: str, key: str
                   ) -> tuple[str, str]:
    """(output path, the flag or key it came from) of a command that continues the file it
    resumes: ``resume`` (--resume), else ``output`` (--output), else the config's ``key``
    (``configured``). An ``output`` other than the ``resume`` file is refused: the resumed
    file is the output."""
    if resume is not None:
        if output is not None and not _same(output, resume):
            raise OutputError("--output", output, f"--resume {resume} continues that file in "
                              "place (it is the output); leave --output out, or give the "
                              "same path")
        return resume, "--resume"
    if output is not None:
        return output, "--output"
    return configured, key


def check_output(flag: str, path: str, *, inputs: tuple[str, ...] = (),
                 overwrite: bool = True) -> None:
    """Raise ``OutputError`` unless ``path`` can be written now: not empty, not a folder,
    not one of ``inputs``, inside a folder that is one (or can be created) and is writable,
    and (unless ``overwrite``) not an existing file."""
    check_given_output(flag, path)
    for given in inputs:
        if given and _same(path, given):
            raise OutputError(flag, path, f"is an input of this command ({given}); writing it "
                              "would destroy it; give another output path")
    folder = _first_existing_folder(path)
    if not os.path.isdir(folder):
        raise OutputError(flag, path, f"{folder} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(flag, path, f"the folder {folder} is not writable")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise OutputError(flag, path, "exists and is not writable")
    if not overwrite and os.path.exists(path):
        raise OutputError(flag, path, "exists; give --overwrite to replace it, or another path")


def check_outputs(flag: str, paths, *, inputs: tuple[str, ...] = (),
                  overwrite: bool = True) -> None:
    """``check_output`` for each of ``paths`` (a command's output and its derived files)."""
    for path in paths:
        check_output(flag, path, inputs=inputs, overwrite=overwrite)

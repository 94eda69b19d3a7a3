"""The project's exceptions: every rejection names the file (or mesh) and the problem."""


class CarpalspecError(Exception):
    """Base class of every error carpalspec raises on purpose."""


class MeshReadError(CarpalspecError, ValueError):
    """A mesh file cannot be read: missing, empty, unknown format, garbage bytes."""


class MeshDefectError(CarpalspecError, ValueError):
    """A mesh was read but has defects that make its spectrum wrong or undefined.

    ``defects`` holds one human-readable line per defect.
    """

    def __init__(self, name: str, defects: tuple[str, ...], context: tuple[str, ...] = ()):
        self.name = name
        self.defects = tuple(defects)
        also = f" (also: {'; '.join(context)})" if context else ""
        super().__init__(
            f"{name}: cannot compute a spectrum: {'; '.join(self.defects)}{also}. "
            "carpalspec.repair() (or the --repair option of the command line) fixes what it can."
        )


class SolverError(CarpalspecError, RuntimeError):
    """The operators or the eigensolver produced something that fails a sanity check."""

"""The project's exceptions: every rejection names the file (or mesh) and the problem."""


class CarpalspecError(Exception):
    """Base class of every error carpalspec raises on purpose."""


class MeshReadError(CarpalspecError, ValueError):
    """A mesh file cannot be read: missing, empty, unknown format, garbage bytes."""


class MeshDefectError(CarpalspecError, ValueError):
    """A mesh was read but has defects that make its spectrum wrong or undefined.

    ``defects`` holds one human-readable line per defect; ``repairable=False`` leaves out the hint
    to :func:`carpalspec.repair` (which repairs surfaces, not tetrahedra).
    """

    def __init__(self, name: str, defects: tuple[str, ...], context: tuple[str, ...] = (), repairable=None):
        self.name = name
        self.defects = tuple(defects)
        also = f" (also: {'; '.join(context)})" if context else ""
        if repairable is None:  # a surface's defects: repair cannot rescale
            repairable = not all("rescale the mesh" in d for d in self.defects)
        hint = " carpalspec.repair() (or the --repair option of the command line) fixes what it can."
        super().__init__(
            f"{name}: cannot compute a spectrum: {'; '.join(self.defects)}{also}.{hint if repairable else ''}"
        )


class RepairError(CarpalspecError, ValueError):
    """A repair would remove so much of a mesh that what is left is not the shape."""


class SolverError(CarpalspecError, RuntimeError):
    """The operators or the eigensolver produced something that fails a sanity check."""


class OutputError(CarpalspecError, OSError):
    """A result cannot be written (no permission, a full disk, a file where a folder should be)."""


class VolumeReadError(CarpalspecError, ValueError):
    """A label volume (NIfTI, NRRD, MetaImage) cannot be read or is not a segmentation."""


class MeshingError(CarpalspecError, ValueError):
    """A label cannot be turned into a surface (empty, too small, not closable)."""


class CohortError(CarpalspecError, ValueError):
    """A cohort description that cannot be used as it is (the message says where and why)."""


class StudyBusyError(CarpalspecError):
    """Another study holds the output folder."""

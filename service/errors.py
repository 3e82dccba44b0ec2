"""Domain errors of the pipeline; only the web layer maps them to HTTP status codes."""


class PipelineError(Exception):
    """Base of every error the pipeline raises for something a client sent or a bundle holds."""

    code = "pipeline_error"


class InvalidCapture(PipelineError, ValueError):
    """The capture is malformed: shapes, counts, units, or transforms are wrong."""

    code = "invalid_capture"


class EmptyRegion(PipelineError, ValueError):
    """No valid depth pixel falls inside the segmentation region."""

    code = "empty_region"


class EmptyPointCloud(PipelineError, ValueError):
    """Fusion produced too few surface points to classify."""

    code = "empty_point_cloud"


class InvalidPointCloud(PipelineError, ValueError):
    """An uploaded point cloud is malformed."""

    code = "invalid_point_cloud"


class BundleError(PipelineError):
    """A model bundle is missing a file, fails its hash check, or does not match the pipeline."""

    code = "bundle_error"

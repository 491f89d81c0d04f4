"""A precondition: the object is low enough for a single palm to handle it safely."""

from rpo_framework.interfaces import CloudState, Precondition, PreconditionResult, SampleContext


class LowObject(Precondition):
    """Passes when the cloud's height (z extent) is at most ``max_height`` metres.

    Tall, thin objects topple under a single palm; this keeps such clouds from being
    sampled for the skill it is attached to.
    """

    name = "low_object"

    def __init__(self, max_height: float = 0.08):
        super().__init__(max_height=max_height)
        self.max_height = float(max_height)

    def check(self, cloud: CloudState, context: SampleContext) -> PreconditionResult:
        height = float(cloud.points[:, 2].max() - cloud.points[:, 2].min())
        if height <= self.max_height:
            return PreconditionResult(True)
        return PreconditionResult(False, f"object is {height:.3f} m tall (> {self.max_height} m)")

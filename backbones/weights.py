"""What loading weights into a model did: the report shared by every checkpoint loader."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class LoadReport:
    """What loading a checkpoint into a model did (GR00T N1.5 official weights, UniSkill ISD, ...).

    Attributes:
        missing: Model keys the checkpoint did not provide (left at their current values).
        unexpected: Checkpoint keys the model has no parameter for.
        loaded: Number of tensors copied into the model.
        ignored: Checkpoint keys known to be unused and skipped on purpose (e.g. GR00T's ``lm_head``, LLM
            layers >= select_layer, SigLIP pooling head).
        mismatched: ``"key: checkpoint (shape) vs model (shape)"`` for tensors whose shapes differ (skipped).
    """

    missing: list[str]
    unexpected: list[str]
    loaded: int
    ignored: list[str] = field(default_factory=list)
    mismatched: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when nothing is missing, unexpected or mis-shaped."""
        return not (self.missing or self.unexpected or self.mismatched)

    def __str__(self) -> str:
        def head(names: list[str]) -> str:
            shown = ", ".join(names[:5])
            return f" [{shown}{', ...' if len(names) > 5 else ''}]" if names else ""

        return (
            f"loaded {self.loaded} tensors; missing {len(self.missing)}{head(self.missing)}; "
            f"unexpected {len(self.unexpected)}{head(self.unexpected)}; "
            f"shape mismatch {len(self.mismatched)}{head(self.mismatched)}; ignored {len(self.ignored)}"
        )

"""``usscan study``: the paper's simulation study (`pipeline`) and its parts (`data`, `eval`,
`params`, `selection`, `report`)."""
from .pipeline import add_arguments, run

__all__ = ["add_arguments", "run"]

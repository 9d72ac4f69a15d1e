"""Reproduction of the paper: claims, computation and the HTML report."""

from .claims import VERDICTS, Claim
from .reproduce import PAPER, Reproduction, reproduce

__all__ = ["PAPER", "VERDICTS", "Claim", "Reproduction", "reproduce"]

"""Episodes (R2R / R4R annotations), R4R joining, toy instructions with sub-instruction alignment, vocabulary."""
from .episodes import Episode, SubInstruction, episodes_to_r2r, load_r2r_annotations, write_r2r_annotations
from .r4r import build_r4r
from .vocab import BOS, EOS, PAD, UNK, Vocabulary, detokenize, tokenize

__all__ = ["Episode", "SubInstruction", "load_r2r_annotations", "write_r2r_annotations", "episodes_to_r2r",
           "build_r4r", "Vocabulary", "tokenize", "detokenize", "PAD", "UNK", "BOS", "EOS"]

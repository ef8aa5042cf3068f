"""model: the LANA network of Wang et al. (CVPR 2023) §3.1 and its checkpoint I/O.

    from lana_explain.model import LanaConfig, LanaModel, save_checkpoint, load_checkpoint
"""
from .checkpoint import (CONFIG_FILE, METADATA_FILE, VOCAB_FILE, WEIGHTS_FILE, checkpoint_digest,
                         load_checkpoint, read_config, save_checkpoint)
from .lana import (ActionOutput, EncoderOutput, LanaConfig, LanaModel, RouteStateOutput,
                   WordCache, WordOutput, action_loss, count_parameters, word_loss)

__all__ = [
    "LanaConfig", "LanaModel", "EncoderOutput", "RouteStateOutput", "ActionOutput", "WordOutput", "WordCache",
    "count_parameters", "word_loss", "action_loss",
    "save_checkpoint", "load_checkpoint", "checkpoint_digest", "read_config",
    "WEIGHTS_FILE", "CONFIG_FILE", "VOCAB_FILE", "METADATA_FILE",
]

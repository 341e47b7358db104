"""The built-in ``tiny`` LLaVA-NeXT backbone: a real ``LlavaNextForConditionalGeneration`` at toy scale.

Nothing is downloaded. :func:`build_tiny_backbone` makes, from code alone,

* a tokenizer built with the ``tokenizers`` library (a WordPiece model over a fixed prompt
  vocabulary, see :func:`build_tiny_tokenizer`) wrapped in ``PreTrainedTokenizerFast``;
* a ``LlavaNextConfig`` with a 2-layer, 64-wide CLIP vision tower on 112 px tiles (patch 14, so
  8 x 8 = 64 patch tokens per tile) and a 2-layer, 128-wide Llama, whose Any-Resolution grid
  pinpoints ``[[224, 224]]`` always give a global view plus a 2 x 2 grid of sub-patches
  (5 tiles of 3 x 112 x 112, the paper's layout at a third of the tile size);
* the model's weights, **randomly initialised** with a fixed seed (transformers' own
  initialisers, ``initializer_range = 0.02``);
* a ``LlavaNextProcessor`` (image processor + tokenizer),

and writes them with ``save_pretrained``; :func:`dearllava.models.vlm.backbone.build_backbone`
reloads them with ``from_pretrained`` exactly as it loads ``llava-hf/llava-v1.6-vicuna-7b-hf``.

What the random weights mean: there is no pretrained VLM at this scale offline, so the tiny
backbone knows nothing about images or language. Its frozen vision tower is a fixed random
feature extractor of depth patches and its frozen language model a fixed random sequence mixer;
only the LoRA adapter, the trajectory head and the ``<goal>`` embedding learn. Results with it
test the *pipeline* (shapes, gradients, the loss falling, save/load, latency), not the
paper's claim that pretrained VLM knowledge helps planning. The shipped copy under
``dearllava/assets/tiny-llava-next`` is built with seed 0 so every adapter trained in this
repository sits on the same base weights; ``dearllava model build-tiny --out DIR`` regenerates it.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from importlib import resources
from pathlib import Path

import torch

from dearllava.errors import ConfigError
from dearllava.models.vlm.tiny_config import TinyBackboneConfig  # re-exported: defined without torch

#: Special tokens of the tiny tokenizer. ``<goal>`` is *not* among them: the planner adds it at
#: load time (:func:`dearllava.models.vlm.prompt.ensure_goal_token`) exactly as for the 7B model.
PAD_TOKEN, BOS_TOKEN, EOS_TOKEN, UNK_TOKEN, IMAGE_TOKEN = "<pad>", "<s>", "</s>", "<unk>", "<image>"
SPECIAL_TOKENS = (PAD_TOKEN, BOS_TOKEN, EOS_TOKEN, UNK_TOKEN, IMAGE_TOKEN)

#: Words of the planning and grounding prompts and of the simulator's object descriptions
#: (lower case: the tokenizer lower-cases its input). Anything else falls back to letter pieces.
PROMPT_WORDS = """
a an the this that these those it its is are was be been being of in on at to from by with without
for into onto over under above below behind front left right ahead near far next between around
and or not no yes if then than as so do does did can could should would will must may might
user assistant system human you your i me my we our they them he she his her what where which who
how why when there here find locate show point detect ground box bounding coordinates image picture
photo view camera depth rgb colour color frame robot base goal target path trajectory plan planning
waypoints keypoints navigate navigation drive move go reach avoid obstacles obstacle collision free
safe safely smooth collisionfree metres meters metre meter x y z forward up down answer found
given current position location relative axis axes chat between curious artificial intelligence
helpful detailed polite answers questions question gives give task please describe object objects
background floor wall door window pillar desk table chair shelf cabinet rack pallet tree bush rock
building tower bench lamp car barrier person people pedestrian man woman child ceiling crate barrel
sitting standing walking lying injured worker red green blue yellow orange purple white black grey
gray brown beige pink cyan dark light small large big tall short wide narrow round square open closed
one two three four five first second third last other another each every all any some only
room corridor hallway office warehouse forest street park garage outdoor indoor entrance exit corner
side top bottom middle center centre edge end start stop turn
"""

#: Punctuation tokens (isolated by the pre-tokenizer).
PUNCTUATION = tuple(".,:;!?=+-*/()[]{}<>'\"_#%&@")


def number_tokens() -> list[str]:
    """``"0.00" .. "0.99"``: single tokens for normalised box coordinates (grounding answers).

    The pre-tokenizer keeps ``0.dd`` (not preceded or followed by another digit) whole; every other
    number is split into single digits and ``"."``, as Llama's tokenizer does.
    """
    return [f"0.{i:02d}" for i in range(100)]


def tiny_vocabulary() -> list[str]:
    """The WordPiece vocabulary, in id order: special tokens, words, letters (+ ``##`` pieces),
    digits, punctuation, number tokens. Deterministic (ids must not change between builds)."""
    vocab: list[str] = list(SPECIAL_TOKENS)
    seen = set(vocab)

    def add(tok: str) -> None:
        if tok not in seen:
            seen.add(tok)
            vocab.append(tok)

    for w in PROMPT_WORDS.split():
        add(w)
    for c in "abcdefghijklmnopqrstuvwxyz":
        add(c)
    for c in "abcdefghijklmnopqrstuvwxyz0123456789":
        add("##" + c)
    for d in "0123456789":
        add(d)
    for p in PUNCTUATION:
        add(p)
    for n in number_tokens():
        add(n)
    return vocab


def build_tiny_tokenizer():
    """A ``PreTrainedTokenizerFast`` over :func:`tiny_vocabulary`, built with ``tokenizers``.

    Pipeline: NFKC + lower-case normaliser; pre-tokenizer = whitespace split, then a regex split that
    isolates ``0.dd`` number tokens, single digits and punctuation; WordPiece model (unknown words
    fall back to letter pieces, so ASCII text never maps to ``<unk>``); ``<s>`` is prepended.
    Special tokens (``<image>``, pad, bos, eos, unk) are never split or lower-cased.
    """
    from tokenizers import Regex, Tokenizer, decoders, models, normalizers, pre_tokenizers, processors
    from transformers import PreTrainedTokenizerFast

    vocab = {tok: i for i, tok in enumerate(tiny_vocabulary())}
    tok = Tokenizer(models.WordPiece(vocab=vocab, unk_token=UNK_TOKEN, max_input_chars_per_word=64))
    tok.normalizer = normalizers.Sequence([normalizers.NFKC(), normalizers.Lowercase()])
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [
            pre_tokenizers.WhitespaceSplit(),
            pre_tokenizers.Split(Regex(r"(?<!\d)0\.\d\d(?!\d)|\d|[^\w\s]|_"), behavior="isolated"),
        ]
    )
    tok.decoder = decoders.WordPiece(prefix="##", cleanup=False)
    bos = vocab[BOS_TOKEN]
    tok.post_processor = processors.TemplateProcessing(
        single=f"{BOS_TOKEN} $A", pair=f"{BOS_TOKEN} $A $B", special_tokens=[(BOS_TOKEN, bos)]
    )
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        bos_token=BOS_TOKEN,
        eos_token=EOS_TOKEN,
        unk_token=UNK_TOKEN,
        pad_token=PAD_TOKEN,
        extra_special_tokens={"image_token": IMAGE_TOKEN},
        padding_side="right",
        model_max_length=2048,
    )
    return fast


def tiny_llava_config(tokenizer, cfg: TinyBackboneConfig | None = None):
    """The ``LlavaNextConfig`` of the tiny backbone for ``tokenizer`` (vocab size = ``len(tokenizer)``)."""
    from transformers import CLIPVisionConfig, LlamaConfig, LlavaNextConfig

    cfg = cfg or TinyBackboneConfig()

    vision = CLIPVisionConfig(
        hidden_size=cfg.vision_hidden,
        intermediate_size=cfg.vision_intermediate,
        num_hidden_layers=cfg.vision_layers,
        num_attention_heads=cfg.vision_heads,
        image_size=cfg.tile,
        patch_size=cfg.patch,
        projection_dim=cfg.vision_hidden,
    )
    text = LlamaConfig(
        vocab_size=len(tokenizer),
        hidden_size=cfg.text_hidden,
        intermediate_size=cfg.text_intermediate,
        num_hidden_layers=cfg.text_layers,
        num_attention_heads=cfg.text_heads,
        num_key_value_heads=cfg.text_heads,
        max_position_embeddings=cfg.max_positions,
        rms_norm_eps=1e-5,
        pad_token_id=tokenizer.pad_token_id,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        tie_word_embeddings=False,
    )
    rows, cols = cfg.grid
    n_side = cfg.tile // cfg.patch
    return LlavaNextConfig(
        vision_config=vision,
        text_config=text,
        image_token_index=tokenizer.convert_tokens_to_ids(IMAGE_TOKEN),
        image_grid_pinpoints=[[rows * cfg.tile, cols * cfg.tile]],
        vision_feature_layer=-2,
        vision_feature_select_strategy="default",
        image_seq_length=n_side * n_side,
        tie_word_embeddings=False,
    )


def tiny_processor(tokenizer, cfg: TinyBackboneConfig | None = None):
    """``LlavaNextProcessor`` for the tiny backbone (CLIP mean/std, bicubic, ``tile`` px tiles)."""
    from transformers import LlavaNextProcessor
    from transformers.models.llava_next.image_processing_pil_llava_next import LlavaNextImageProcessorPil

    cfg = cfg or TinyBackboneConfig()
    rows, cols = cfg.grid
    image_processor = LlavaNextImageProcessorPil(
        size={"shortest_edge": cfg.tile},
        crop_size={"height": cfg.tile, "width": cfg.tile},
        image_grid_pinpoints=[[rows * cfg.tile, cols * cfg.tile]],
    )
    return LlavaNextProcessor(
        image_processor=image_processor,
        tokenizer=tokenizer,
        patch_size=cfg.patch,
        vision_feature_select_strategy="default",
        image_token=IMAGE_TOKEN,
        num_additional_image_tokens=1,
    )


def build_tiny_backbone(out_dir: str | Path, cfg: TinyBackboneConfig | None = None) -> Path:
    """Build the tiny backbone (random init, ``cfg.seed``) and ``save_pretrained`` model + processor.

    Writes ``model.safetensors``, ``config.json``, the tokenizer and processor files and
    ``tiny_build.json`` (the :class:`TinyBackboneConfig` used) into ``out_dir``. Returns the folder.
    """
    from transformers import LlavaNextForConditionalGeneration

    cfg = cfg or TinyBackboneConfig()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tokenizer = build_tiny_tokenizer()
    config = tiny_llava_config(tokenizer, cfg)
    state = torch.random.get_rng_state()
    try:
        torch.manual_seed(cfg.seed)
        model = LlavaNextForConditionalGeneration(config).to(torch.float32).eval()
    finally:
        torch.random.set_rng_state(state)
    model.save_pretrained(out)
    tiny_processor(tokenizer, cfg).save_pretrained(out)
    (out / "tiny_build.json").write_text(json.dumps(asdict(cfg), indent=2) + "\n")
    return out


TINY = "tiny"
#: The tiny backbone with its vision tower pretrained on simulator labels (``dearllava model pretrain-tiny``).
TINY_SIM = "tiny-sim"
#: ``tiny-sim`` whose vision tower was also taught depth (floor/obstacle and depth-bin labels from the
#: camera geometry; ``dearllava model pretrain-tiny --backbone tiny-sim --depth-data DIR...``): the
#: backbone of the shipped planning and grounding adapters.
TINY_SIM_DEPTH = "tiny-sim-depth"

#: Built-in tiny backbones -> (package asset folder under ``dearllava/assets``, command that rebuilds it).
TINY_BACKBONES: dict[str, tuple[str, str]] = {
    TINY: ("tiny-llava-next", "dearllava model build-tiny --out {path}"),
    TINY_SIM: ("tiny-sim-llava-next", "dearllava model pretrain-tiny --out {path}"),
    TINY_SIM_DEPTH: (
        "tiny-sim-depth-llava-next",
        "dearllava model pretrain-tiny --backbone tiny-sim --depth-data DIR... --out {path}",
    ),
}


def transplant_vision_tower(source_dir: str | Path, target_dir: str | Path) -> int:
    """Copy the vision tower weights of the tiny backbone in ``source_dir`` into the one in
    ``target_dir`` (same vision sizes; the language model, projector and ``image_newline`` of the
    target stay as built). The source's ``vision_pretrain.json`` record, if any, is copied too, with
    ``"transplanted_from"`` added. Returns the number of tensors copied.

    Raises :class:`ConfigError` when the vision configurations differ.
    """
    from safetensors.torch import load_file, save_file

    src, dst = Path(source_dir), Path(target_dir)
    src_cfg = json.loads((src / "config.json").read_text(encoding="utf-8"))["vision_config"]
    dst_cfg = json.loads((dst / "config.json").read_text(encoding="utf-8"))["vision_config"]
    sizes = ("hidden_size", "intermediate_size", "num_hidden_layers", "num_attention_heads", "image_size", "patch_size")
    if any(src_cfg.get(k) != dst_cfg.get(k) for k in sizes):
        raise ConfigError(f"vision towers differ: {src} has {[src_cfg.get(k) for k in sizes]}, "
                          f"{dst} {[dst_cfg.get(k) for k in sizes]} ({', '.join(sizes)})")
    source, target = load_file(str(src / "model.safetensors")), load_file(str(dst / "model.safetensors"))
    tower = [k for k in target if "vision_tower" in k]
    missing = [k for k in tower if k not in source or source[k].shape != target[k].shape]
    if missing or not tower:
        raise ConfigError(f"{src} lacks vision tower tensors of {dst}: {missing[:3] or 'none found'}")
    for k in tower:
        target[k] = source[k].clone()
    save_file(target, str(dst / "model.safetensors"), metadata={"format": "pt"})
    record_file = src / "vision_pretrain.json"
    if record_file.is_file():
        record = json.loads(record_file.read_text(encoding="utf-8"))
        record["transplanted_from"] = str(src)
        (dst / "vision_pretrain.json").write_text(json.dumps(record, indent=2) + "\n")
    return len(tower)


def tiny_backbone_asset_dir(name: str) -> Path:
    """Package-data folder of a built-in tiny backbone (``tiny``, ``tiny-sim``, ``tiny-sim-depth``)."""
    if name not in TINY_BACKBONES:
        raise ConfigError(f"no built-in tiny backbone named {name!r}; known: {sorted(TINY_BACKBONES)}")
    return Path(str(resources.files("dearllava") / "assets" / TINY_BACKBONES[name][0]))


def tiny_asset_dir() -> Path:
    """Folder of the shipped tiny backbone (package data ``dearllava/assets/tiny-llava-next``)."""
    return tiny_backbone_asset_dir("tiny")


def tiny_sim_asset_dir() -> Path:
    """Folder of the shipped ``tiny-sim`` backbone: the tiny backbone with its vision tower pretrained
    on simulator labels (package data ``dearllava/assets/tiny-sim-llava-next``)."""
    return tiny_backbone_asset_dir("tiny-sim")


def tiny_sim_depth_asset_dir() -> Path:
    """Folder of the shipped ``tiny-sim-depth`` backbone: ``tiny-sim`` with its vision tower also taught
    depth (package data ``dearllava/assets/tiny-sim-depth-llava-next``)."""
    return tiny_backbone_asset_dir("tiny-sim-depth")

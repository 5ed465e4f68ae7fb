#!/usr/bin/env python3
"""Exports the original LSeg checkpoint (lang-seg, Li et al. 2022: ViT-L/16 image encoder +
CLIP ViT-B/32 text encoder) to the two ONNX graphs `vision/lseg` takes, for users who have
the weights (none ship with cellflow, and none can be fetched here):

    python3 export_lseg.py --lang-seg PATH/TO/lang-seg --checkpoint demo_e200.ckpt --out models/lseg_vitl16

writes OUT/image/model.onnx (+ model.toml) and OUT/text/model.onnx (+ model.toml, tokenizer.json
needs to be placed beside it: the CLIP BPE tokenizer in Hugging Face `tokenizer.json` form).

1. **Image graph apart from the text graph.** LSegNet's forward scores pixel features against
   the text features inside the graph; the export wraps only the image path: `pretrained` ViT
   + `scratch` refinenets + `head1` (the 1x1 projection to 512) — the per-pixel features
   *before* the normalisation and the dot product with text features, at stride 2
   (`out_c` = 512). `vision/lseg` does the normalisation, the cosine with the label
   embeddings, the 1/0.07 temperature and the bilinear upsampling itself.
2. **fp16 casts removed.** lang-seg runs under autocast and keeps CLIP in half precision; the
   model is converted with `.float()` and exported outside autocast, so the graph is float32
   end to end (ONNX Runtime's CPU provider has no half-precision kernels for most ops).
3. Input `image` [1, 3, H, W] (RGB, (x/255 - 0.5)/0.5), H and W multiples of 32 (dynamic);
   output `features` [1, 512, H/2, W/2]. opset 17.
4. The text graph: CLIP's text transformer with `text_projection` applied to every token
   (`text_features` [1, 77, 512]); `vision/lseg` pools at the end-of-text token (`pooling =
   "eot"`), 77 tokens padded.

Then check the result: `python3 tools/export_lseg/check_contract.py OUT/image/model.toml`. The
same check runs on the small model trained here (models/lseg_cell), which follows the same
contract with 384-d MiniLM features.
"""

import argparse
import hashlib
import pathlib
import sys


def sha256(path):
    return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--lang-seg", type=pathlib.Path, required=True, help="a checkout of the lang-seg repository")
    parser.add_argument("--checkpoint", type=pathlib.Path, required=True)
    parser.add_argument("--out", type=pathlib.Path, required=True)
    parser.add_argument("--text-only", action="store_true")
    args = parser.parse_args()
    sys.path.insert(0, str(args.lang_seg))
    import torch

    from modules.lseg_module import LSegModule  # lang-seg's own code, from the user's checkout

    module = LSegModule.load_from_checkpoint(str(args.checkpoint), map_location="cpu", backbone="clip_vitl16_384",
                                             num_features=256, arch_option=0, block_depth=0, activation="lrelu")
    net = module.net.float().eval()  # fp16 casts removed: float32 throughout

    class ImageEncoder(torch.nn.Module):
        """LSegNet's image path up to the per-pixel 512-d features (no text, no argmax)."""

        def __init__(self, lseg):
            super().__init__()
            self.lseg = lseg

        def forward(self, image):
            from modules.models.lseg_blocks import forward_vit

            n = self.lseg
            l1, l2, l3, l4 = forward_vit(n.pretrained, image)
            p4 = n.scratch.refinenet4(n.scratch.layer4_rn(l4))
            p3 = n.scratch.refinenet3(p4, n.scratch.layer3_rn(l3))
            p2 = n.scratch.refinenet2(p3, n.scratch.layer2_rn(l2))
            p1 = n.scratch.refinenet1(p2, n.scratch.layer1_rn(l1))
            return n.scratch.head1(p1)

    class TextEncoder(torch.nn.Module):
        def __init__(self, clip):
            super().__init__()
            self.clip = clip

        def forward(self, input_ids):
            c = self.clip
            x = c.token_embedding(input_ids).float() + c.positional_embedding.float()
            x = c.transformer(x.permute(1, 0, 2)).permute(1, 0, 2)
            return c.ln_final(x).float() @ c.text_projection.float()

    out = args.out
    if not args.text_only:
        (out / "image").mkdir(parents=True, exist_ok=True)
        path = out / "image/model.onnx"
        torch.onnx.export(ImageEncoder(net), (torch.zeros(1, 3, 384, 384),), str(path), input_names=["image"],
                          output_names=["features"], opset_version=17, dynamo=False,
                          dynamic_axes={"image": {2: "height", 3: "width"}, "features": {2: "fh", 3: "fw"}})
        (out / "image/model.toml").write_text(f'''name = "lseg_vitl16"
file = "model.onnx"
sha256 = "{sha256(path)}"
licence = "MIT (lang-seg); CLIP weights MIT (OpenAI)"
provenance = "tools/export_lseg/export_lseg.py --checkpoint {args.checkpoint.name}"

[[inputs]]
name = "image"
dtype = "f32"
shape = [1, 3, -1, -1]

[[outputs]]
name = "features"
dtype = "f32"
shape = [1, 512, -1, -1]

[normalisation]
mean = [0.5, 0.5, 0.5]
std = [0.5, 0.5, 0.5]

[lseg]
stride = 2
side_multiple = 32
temperature = 0.07
embedding_dim = 512
text_model = "clip-vit-b32"
prompt = "{{}}"
''')
    (out / "text").mkdir(parents=True, exist_ok=True)
    path = out / "text/model.onnx"
    torch.onnx.export(TextEncoder(net.clip_pretrained), (torch.zeros(1, 77, dtype=torch.long),), str(path),
                      input_names=["input_ids"], output_names=["text_features"], opset_version=17, dynamo=False)
    template = (pathlib.Path(__file__).resolve().parents[2] / "models/clip_text/model.toml.example").read_text()
    (out / "text/model.toml").write_text(template.replace("0" * 64, sha256(path)))
    print(f"wrote {out}; place CLIP's tokenizer.json in {out / 'text'} and run check_contract.py")


if __name__ == "__main__":
    main()

"""Draw a contact sheet of the corpus: two point clouds per class, titled with the class name.

``python -m model_export.figures.corpus_gallery [--corpus data/corpus/corpus.npz]`` writes
``reports/figures/corpus_gallery.png``; without a cache it builds a small corpus first.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from model_export.corpus.build import ShapeCorpus, build_corpus, load_corpus  # noqa: E402


def draw_gallery(corpus: ShapeCorpus, out: Path, *, per_class: int = 2, seed: int = 0) -> Path:
    """Save a grid of scatter plots, ``per_class`` random training clouds of every class."""
    rng = np.random.default_rng(seed)
    n_classes = len(corpus.class_names)
    cols = 10
    rows = -(-n_classes * per_class // cols)
    fig = plt.figure(figsize=(cols * 1.6, rows * 1.75), dpi=90)
    for c, name in enumerate(corpus.class_names):
        members = np.flatnonzero(corpus.labels == c)
        for k, index in enumerate(rng.choice(members, min(per_class, len(members)), replace=False)):
            ax = fig.add_subplot(rows, cols, c * per_class + k + 1, projection="3d")
            p = corpus.points[index][::2]
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.3, c=p[:, 2], cmap="viridis")
            ax.set(xlim=(-1, 1), ylim=(-1, 1), zlim=(-1, 1))
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=20, azim=-60)
            ax.set_axis_off()
            ax.set_title(name, fontsize=7, pad=-2)
    fig.subplots_adjust(0, 0, 1, 0.98, 0, 0.05)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--corpus", type=Path, default=Path("data/corpus/corpus.npz"))
    parser.add_argument("--out", type=Path, default=Path("reports/figures/corpus_gallery.png"))
    args = parser.parse_args(argv)
    corpus = load_corpus(args.corpus) if args.corpus.is_file() else build_corpus(0, 4)
    print(draw_gallery(corpus, args.out))


if __name__ == "__main__":
    main()

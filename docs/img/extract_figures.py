"""Make the walkthrough's pictures small: the report's own embedded figures and screenshots,
re-encoded as 64-colour PNGs at 800-900 px (a few tens of kB each instead of ~100 kB).

Usage (see docs/walkthrough.md for the commands that make the inputs):
    python docs/img/extract_figures.py plain.html added.html top.png docs/img [breakdown.png ...]
"""

from __future__ import annotations

import base64
import io
import re
import sys
from pathlib import Path

from PIL import Image


def figures(path: str | Path) -> list[bytes]:
    """The PNGs embedded in a report, in page order."""
    text = Path(path).read_text(encoding="utf-8")
    return [base64.b64decode(b) for b in re.findall(r"data:image/png;base64,([A-Za-z0-9+/=]+)", text)]


def save(src: bytes | str | Path, out: Path, width: int = 800) -> None:
    im = (Image.open(io.BytesIO(src)) if isinstance(src, bytes) else Image.open(src)).convert("RGB")
    if im.width > width:
        im = im.resize((width, round(im.height * width / im.width)), Image.LANCZOS)
    im.quantize(colors=64, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)


def main(argv: list[str]) -> None:
    plain, added, top, out_dir, *extra = argv
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    a, b = figures(plain), figures(added)
    save(top, out / "report-headline.png")
    save(a[0], out / "power-before.png")  # measured vs modeled, default model
    save(a[2], out / "residual-vs-inputs.png")
    save(a[3], out / "energy-by-effect.png")
    save(b[-1], out / "before-after.png")  # the --add report's last figure
    for path in extra:
        save(path, out / Path(path).name, 900)


if __name__ == "__main__":
    main(sys.argv[1:])

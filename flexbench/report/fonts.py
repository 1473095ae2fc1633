"""The figures' typeface: matplotlib's own DejaVu Sans, cut once to the characters a figure uses.

A PDF figure embeds each font it uses as a Type 42 subset (text stays text, which publishers'
checks ask for). matplotlib subsets the font file named for every figure with fontTools, and for
DejaVu Sans (6,241 glyphs, OpenType layout tables of 0.4 MB) that is most of a PDF's cost: 36
subsets took about 4 s CPU for the paper's 9 figures. So the house style uses *Flexbench Sans*:
the four DejaVu Sans faces that matplotlib ships, subset once to the scripts a label may hold
(:data:`CHARACTERS`: Latin, Greek, punctuation, super- and subscripts, letter-like symbols,
arrows, mathematical operators) without the layout tables matplotlib's renderer does not read
(GSUB, GPOS, GDEF, MATH), and renamed (the Bitstream Vera licence of DejaVu asks a modified font
to carry another name). The glyphs are DejaVu's own outlines and advances; a character outside
the cut falls back to the full DejaVu Sans (:func:`rc` lists it second), so nothing is lost.

The cut files are built on first use (about 0.3 s) into matplotlib's cache directory, keyed by
the source files, fontTools' version and the character set, and reused by every later process;
registration is per process (forked workers inherit it).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

__all__ = ["FAMILY", "CHARACTERS", "rc", "register"]

#: The house typeface's family name.
FAMILY = "Flexbench Sans"

#: Unicode ranges kept (inclusive): Basic Latin, Latin-1, Latin Extended-A/B, Greek and Coptic,
#: General Punctuation, Superscripts and Subscripts, Letterlike Symbols, Number Forms, Arrows,
#: Mathematical Operators, Miscellaneous Technical.
CHARACTERS = ((0x20, 0x7E), (0xA0, 0x24F), (0x370, 0x3FF), (0x2000, 0x206F), (0x2070, 0x209F),
              (0x2100, 0x218F), (0x2190, 0x21FF), (0x2200, 0x22FF), (0x2300, 0x23FF))

#: matplotlib's file of each face, and the name of its cut copy.
_FACES = {"DejaVuSans": "FlexbenchSans", "DejaVuSans-Oblique": "FlexbenchSans-Oblique",
          "DejaVuSans-Bold": "FlexbenchSans-Bold", "DejaVuSans-BoldOblique": "FlexbenchSans-BoldOblique"}
_DROPPED = ["GSUB", "GPOS", "GDEF", "MATH", "FFTM"]
_registered: dict[str, object] | None = None


def rc() -> dict[str, object]:
    """The rcParams that draw text and mathtext in :data:`FAMILY` (registering it first).

    Falls back to matplotlib's DejaVu Sans (``{}``: the rcParams unchanged) if the cut cannot be
    made, so that a figure is never lost to its font."""
    global _registered
    if _registered is None:
        try:
            register()
            _registered = {
                "font.family": [FAMILY, "DejaVu Sans"],          # the second draws what the cut lacks
                "mathtext.fontset": "custom", "mathtext.rm": FAMILY, "mathtext.sf": FAMILY,
                "mathtext.it": f"{FAMILY}:italic", "mathtext.bf": f"{FAMILY}:bold",
                "mathtext.bfit": f"{FAMILY}:italic:bold", "mathtext.fallback": "stixsans",
                # the custom set loads every face it names: these two as the dejavusans set has them
                "mathtext.cal": f"{FAMILY}:italic", "mathtext.tt": "DejaVu Sans Mono",
            }
        except Exception:  # noqa: BLE001  (a read-only or broken font setup: the stock fonts draw)
            _registered = {}
    return dict(_registered)


def register() -> list[Path]:
    """Build (once, cached on disk) and register the four faces of :data:`FAMILY` with
    matplotlib's font manager; returns their files."""
    import matplotlib
    from matplotlib import font_manager

    paths = [_cut(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / f"{src}.ttf", dst)
             for src, dst in _FACES.items()]
    known = {entry.fname for entry in font_manager.fontManager.ttflist}
    for p in paths:
        if str(p) not in known:
            font_manager.fontManager.addfont(str(p))
    return paths


def _cut(src: Path, name: str) -> Path:
    import fontTools

    data = src.read_bytes()
    key = hashlib.sha256(data + repr((fontTools.version, CHARACTERS, _DROPPED, 1)).encode()).hexdigest()[:16]
    for base in _cache_dirs():
        out = base / f"{name}-{key}.ttf"
        if out.is_file():
            return out
        try:
            base.mkdir(parents=True, exist_ok=True)
            _write_cut(src, out)
            return out
        except OSError:
            continue
    raise OSError("no writable directory for the figures' fonts")


def _cache_dirs() -> list[Path]:
    import matplotlib

    return [Path(matplotlib.get_cachedir()) / "flexbench-fonts",
            Path(tempfile.gettempdir()) / f"flexbench-fonts-{os.getuid() if hasattr(os, 'getuid') else 0}"]


def _write_cut(src: Path, out: Path) -> None:
    from fontTools import subset

    opts = subset.Options(glyph_names=True, recommended_glyphs=True, notdef_outline=True,
                          name_IDs=["*"], name_languages=["*"], name_legacy=True)
    opts.drop_tables += _DROPPED
    font = subset.load_font(str(src), opts)
    sub = subset.Subsetter(opts)
    sub.populate(unicodes=[c for lo, hi in CHARACTERS for c in range(lo, hi + 1)])
    sub.subset(font)
    for rec in font["name"].names:
        text = rec.toUnicode()
        if "DejaVu" in text and rec.nameID in (1, 3, 4, 6, 16, 17, 21):
            rec.string = text.replace("DejaVu Sans", FAMILY).replace("DejaVuSans", FAMILY.replace(" ", ""))
    # Written beside the final name and moved there: a concurrent process sees all of it or none.
    fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            font.save(fh)
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise

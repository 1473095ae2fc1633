"""The figures' typeface (flexbench.report.fonts): DejaVu Sans cut to the labels' characters, the same
glyphs, and a character outside the cut still drawn (by the full DejaVu Sans)."""

from __future__ import annotations

import io
import re
import warnings

import pytest

pytest.importorskip("matplotlib")

from flexbench.report import figures, fonts  # noqa: E402


def _pdf_fonts(text: str) -> set[str]:
    with figures._style() as plt:
        fig = plt.figure(figsize=(2, 1))
        fig.text(0.1, 0.5, text)
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("error")            # a missing glyph would warn
            fig.savefig(buf, format="pdf")
        plt.close(fig)
    return {m.decode().split("+", 1)[1] for m in re.findall(rb"/FontName /([A-Z]{6}\+[\w-]+)", buf.getvalue())}


def test_labels_are_embedded_in_the_cut_font_only():
    used = _pdf_fonts(r"RMS error $\|e\|$ of $\theta_2$ (rad), $\Delta\tau$ in N m, $\omega_N$ = 19.1 rad/s, 10$^{-3}$")
    assert used and all(name.startswith("FlexbenchSans") for name in used), used


def test_a_character_outside_the_cut_falls_back_to_dejavu_sans():
    assert "Ж" not in {chr(c) for lo, hi in fonts.CHARACTERS for c in range(lo, hi + 1)}
    used = _pdf_fonts("controller Ж")
    assert "DejaVuSans" in used and "FlexbenchSans" in used, used


def test_the_cut_keeps_dejavus_outlines_and_advances():
    import matplotlib
    from fontTools.ttLib import TTFont
    from pathlib import Path

    src = TTFont(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf")
    cut = TTFont(fonts.register()[0])
    assert cut["name"].getDebugName(1) == fonts.FAMILY
    for ch in "aθτ∑−Δ0":
        g_src, g_cut = src.getBestCmap()[ord(ch)], cut.getBestCmap()[ord(ch)]
        assert src["hmtx"][g_src] == cut["hmtx"][g_cut]
        a, b = src["glyf"][g_src], cut["glyf"][g_cut]
        assert a.getCoordinates(src["glyf"])[0] == b.getCoordinates(cut["glyf"])[0]
    assert cut["maxp"].numGlyphs < src["maxp"].numGlyphs / 3
    assert "GPOS" not in cut and "GSUB" not in cut

"""Analysis: what turns episode CSVs into tables, claims, figures and pictures.

- :mod:`mtrlx.analysis.report`: tables, summary and REPORT.md from a folder of episode CSVs;
- :mod:`mtrlx.analysis.markdown`: the REPORT.md text;
- :mod:`mtrlx.analysis.claims`: the paper's claims tested over seeds;
- :mod:`mtrlx.analysis.figures`: world pictures;
- :mod:`mtrlx.analysis.render`: an episode rendered as frames and a GIF.

May import everything up to :mod:`mtrlx.evaluate`.
"""

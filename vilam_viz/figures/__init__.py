"""Figures stage: matplotlib figures and Markdown/CSV/LaTeX tables from run results."""

# No rerun here (docs/architecture.md); `figures.style` holds the colours the recordings share. Import
# `vilam_viz.figures.plots` for figures (pulls matplotlib) and `vilam_viz.figures.tables` for the
# metrics table (no matplotlib).

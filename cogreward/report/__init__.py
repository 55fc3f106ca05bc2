"""``cogreward report``: one self-contained HTML file of a study's findings.

The report puts together what the other commands wrote, in this order: the dataset (through
the ``cogdata`` loader), the cleaning of each recording (``derivatives/cogpipe``), the ERP
statistics and figures (``derivatives/erp``), the labels (with their agreement with the truth
on simulated data), the reward model (``train-reward``'s folder) and the driving benchmark
(``bench-rl``'s folder). Each section shows the provenance records of its inputs; a step
without output shows "Not run" and the command that produces it.

It is an :class:`mne.Report`, the field's convention: figures the commands saved are added
with ``add_image`` (base64 PNG inside the page), the label histogram with ``add_figure``,
tables and provenance with ``add_html``, and ``save(..., open_browser=False)`` writes one
file. Checked with mne 1.13: the saved page inlines its CSS and JavaScript (Bootstrap,
jQuery, highlight.js) and fetches nothing; the only ``http(s)`` strings in it are licence
comments of those scripts and the footer's link to mne.tools, which a browser does not load
(``tests/test_report.py`` renders the page in Chromium with every network request refused).
Where mne.Report does not fit, this package does the work itself:

- tables: mne.Report has no table element; they are HTML built here (:mod:`.markup`), and
  the Markdown tables ``train-reward`` and ``bench-rl`` write are converted by a small reader
  of exactly that Markdown (:func:`.markup.markdown_tables`), not a Markdown library;
- provenance and "not run": no such element either; they are ``add_html`` blocks, tagged
  ``provenance`` and ``not-run`` so that the report's tag filter can hide or show them;
- links to each recording's MNE report: plain relative links in an ``add_html`` table
  (mne.Report embeds content, it does not link files); they work while the report stays
  where it was written relative to the dataset.
"""

from .build import build_report

__all__ = ["build_report"]

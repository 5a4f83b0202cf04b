"""The post-mission report: figures, one self-contained HTML page (or a PDF).

>>> report = build_report("field-test-1.parquet", "vehicles/auv-r.toml")   # doctest: +SKIP
>>> write_report(report, "report.html")                                     # doctest: +SKIP

``document`` is the report as data (sections, tables, figures, notices), ``loading`` its input,
``build`` the analysis (replay, fits, gate, reruns), ``sections`` turns that into sections,
``figures`` and ``interactive`` draw (no I/O), ``html`` renders and writes the page.
See docs/report.md.
"""

from auvlog.report.build import build_report
from auvlog.report.document import (
    SECTIONS,
    Notice,
    Report,
    ReportFigure,
    Section,
    Table,
    report_summary,
)
from auvlog.report.html import write_report

__all__ = [
    "SECTIONS",
    "Notice",
    "Report",
    "ReportFigure",
    "Section",
    "Table",
    "build_report",
    "report_summary",
    "write_report",
]

"""The post-mission report: figures, one self-contained HTML page (or a PDF).

>>> report = build_report("field-test-1.parquet", "vehicles/auv-r.toml")   # doctest: +SKIP
>>> write_report(report, "report.html")                                     # doctest: +SKIP

``figures`` holds the matplotlib figures (no I/O), ``html`` the page, ``build`` the
orchestration (load, replay, fit, rerun). See docs/report.md.
"""

from auvlog.report.build import (
    SECTIONS,
    Notice,
    Report,
    ReportFigure,
    Section,
    Table,
    build_report,
    report_summary,
    write_report,
)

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

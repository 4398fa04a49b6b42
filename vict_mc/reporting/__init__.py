"""Reports: the Markdown/HTML report, the reliability section, the paper's figure set, the
figure style, the label registry and the figure check.

:func:`along_rail` (each sleeper's peaks over the instances, from ``supports.parquet``) is the
computation behind the report's section along the rail, for the API too."""

from .rail import along_rail

__all__ = ["along_rail"]

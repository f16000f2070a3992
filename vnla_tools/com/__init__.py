"""Object co-occurrence matrices: COM, COM-RO and COM-WS (spec/com.md)."""

from __future__ import annotations

from vnla_tools.com.build import ComBuild, build_com, build_com_files, default_prefix
from vnla_tools.com.figures import plot_com_heatmap
from vnla_tools.com.outputs import ComPaths, load_com
from vnla_tools.com.variants import ComOptions

__all__ = [
    "ComBuild",
    "ComOptions",
    "ComPaths",
    "build_com",
    "build_com_files",
    "default_prefix",
    "load_com",
    "plot_com_heatmap",
]

# The documentation site's hook: results from outside docs/, docstrings' roles as code.
"""MkDocs hook (``hooks:`` in ``mkdocs.yml``).

The figures, clips and reports live where the commands write them (``benchmarks/results/``,
``baselines/results/``), and mkdocs serves only ``docs/``. :func:`on_files` adds them to the
site at their repository paths, nothing is copied into ``docs/`` and a clean clone builds (no
symlink). A page links them by their path from the page's file (``docs/grid.md``:
``../benchmarks/results/fig_grid.png``), which is right where Markdown is read as files (GitHub,
an editor); :func:`on_page_markdown` drops the ``../`` that leaves ``docs/``, so the site finds
them beside its pages. The reports (:data:`REPORTS`) become pages of the nav; a listed report
that is missing fails the strict build, as does a page's link to a figure that is not there.

:func:`on_page_content` turns the Sphinx roles of the docstrings (``:class:`Foo```, rendered
as ``:class:<code>Foo</code>``) into plain code in the API pages.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File, Files

# media served by glob, wherever the commands wrote them
MEDIA = (
    "benchmarks/results/*.png",
    "benchmarks/results/clips/*.png",
    "benchmarks/results/clips/*.mp4",
    "benchmarks/results/clips/*.gif",
    "baselines/results/*.png",
)
# generated reports shown as pages (each is in the nav of mkdocs.yml)
REPORTS = (
    "benchmarks/results/README.md",
    "benchmarks/results/summary.md",
    "benchmarks/results/claims.md",
    "benchmarks/results/stats.md",
    "benchmarks/results/cross_backend.md",
    "benchmarks/results/scaling.md",
    "benchmarks/results/grid.md",
    "benchmarks/results/robustness.md",
    "baselines/results/study.md",
    "baselines/results/grid_learned.md",
    "baselines/results/learned.md",
    "baselines/results/offline.md",
)
ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj|const):(<code>)~?")
# a link or src from a page of docs/ to one of the folders above, out of docs/ and back in
OUT_OF_DOCS = re.compile(r'(\]\(|src=")((?:\.\./)+)((?:benchmarks|baselines)/results/)')


def _repo(config) -> Path:
    return Path(config.config_file_path).resolve().parent


def on_config(config):
    """``mkdocs serve`` rebuilds when a result changes."""
    for folder in ("benchmarks/results", "baselines/results"):
        config.watch.append(str(_repo(config) / folder))
    return config


def on_files(files: Files, config) -> Files:
    repo = _repo(config)
    paths = [p for pattern in MEDIA for p in sorted(repo.glob(pattern))]
    paths += [repo / r for r in REPORTS if (repo / r).is_file()]
    for path in paths:
        uri = path.relative_to(repo).as_posix()
        if files.get_file_from_path(uri) is None:
            files.append(File(uri, str(repo), config.site_dir, config.use_directory_urls))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    """``../benchmarks/results/x.png`` from ``docs/page.md`` is ``benchmarks/results/x.png``
    on the site (one ``../`` fewer at every depth)."""
    depth = page.file.src_uri.count("/")

    def inward(match: re.Match) -> str:
        ups = match.group(2)
        if len(ups) // 3 != depth + 1:
            return match.group(0)
        return match.group(1) + "../" * depth + match.group(3)

    return OUT_OF_DOCS.sub(inward, markdown)


def on_page_content(html: str, page, config, files) -> str:
    return ROLE.sub(r"\1", html)

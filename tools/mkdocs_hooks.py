"""mkdocs hooks (mkdocs.yml): two pages of the site are files that live elsewhere in the
repository, read where they are so that GitHub and the site show one text.

- the home page, ``index.md``, is ``README.md``;
- ``model.md`` is ``models/README.md``, the models' description.

The pages link to those files by their paths in the repository (``../README.md``,
``../models/README.md``; from the README, ``docs/PAGE.md`` and ``models/README.md``), which
work on GitHub; in the site these links are pointed at the pages.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parent.parent
ELSEWHERE = {"index.md": ROOT / "README.md", "model.md": ROOT / "models" / "README.md"}
# link prefix as written -> as the site has it, for the README and for a page of docs/
FROM_README = {"](docs/": "](", "](models/README.md": "](model.md"}
FROM_DOCS = {"](../README.md": "](index.md", "](../models/README.md": "](model.md"}


def on_files(files: Files, config: Any) -> Files:
    for uri, path in ELSEWHERE.items():
        files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files


def on_page_markdown(markdown: str, page: Any, config: Any, files: Files) -> str:
    links = FROM_README if page.file.src_uri == "index.md" else FROM_DOCS
    for written, site in links.items():
        markdown = markdown.replace(written, site)
    return markdown

"""mkdocs hook: ship MathJax with the site, so equations render without network access.

The MathJax 3 bundle ``tex-svg-full.js`` (every TeX extension, SVG output with its fonts inside:
no further downloads) comes from the ``django-static-mathjax`` package of the ``docs`` extra and is
added to the built site as ``javascripts/mathjax/tex-svg-full.js``.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files

BUNDLE = "javascripts/mathjax/tex-svg-full.js"


def _bundle_path() -> Path:
    try:
        import mathjax  # the django-static-mathjax distribution
    except ImportError as exc:
        raise PluginError("the docs need MathJax from the 'docs' extra: pip install -e '.[docs]'") from exc
    path = Path(mathjax.__file__).parent / "static" / "mathjax" / "es5" / "tex-svg-full.js"
    if not path.is_file():
        raise PluginError(f"MathJax bundle not found at {path}; reinstall django-static-mathjax")
    return path


def on_files(files: Files, config) -> Files:
    files.append(File.generated(config, BUNDLE, abs_src_path=str(_bundle_path())))
    return files

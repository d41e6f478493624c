"""Build bankc's API reference from the docstrings (pdoc, numpydoc sections).

    python docs/api/build.py [OUT_DIR]          # default: docs/api/html (not committed)

Documents every public module of the package, the private ones (a leading underscore) and
``bankc.__main__`` excepted. pdoc is in the ``[test]`` extra; tests/test_api_docs.py runs this
script with warnings as errors.
"""

from __future__ import annotations

import pkgutil
import sys
import warnings
from pathlib import Path

from pdoc import doc, render

import bankc

DEFAULT_OUT = Path(__file__).resolve().parent / "html"

#: pdoc cannot resolve postponed annotations of a NamedTuple's generated __init__ (pdoc issue
#: 765, open); the fields themselves render with their types. Any other warning stays.
KNOWN_PDOC_BUG = (r"Error parsing type annotation ForwardRef\('\w+(\.\w+)?'\) "
                  r"for bankc\.runtime(\.controller)?\.StepResult\.__init__\.")
#: The fields of ``Controllers`` and ``Bank`` are made from ``bankc.format.LAYOUT``
#: (``dataclasses.make_dataclass``), so no source line declares them and pdoc says it
#: assumes the current file; they render with their types, and the class docstrings
#: describe them.
LAYOUT_FIELDS = r"Cannot determine where bankc(\.\w+)*\.(Controllers|Bank)\.\w+ is taken from"


def public_modules() -> list[str]:
    """``bankc`` and every submodule without a leading underscore in its dotted name.

    Listed one by one: pdoc alone would follow a package's ``__all__``, which names the
    API of ``bankc.runtime`` and ``bankc.sim``, not their modules.
    """
    names = ["bankc"]
    for info in pkgutil.walk_packages(bankc.__path__, "bankc."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return names


def build(out: Path = DEFAULT_OUT) -> Path:
    """Render the reference into ``out`` (created); returns the path of its index page.

    What ``pdoc.pdoc(..., output_directory=out)`` does, on the module list above.
    """
    out = Path(out)
    warnings.filterwarnings("ignore", message=KNOWN_PDOC_BUG, category=UserWarning)
    warnings.filterwarnings("ignore", message=LAYOUT_FIELDS, category=UserWarning)
    render.configure(docformat="numpy", footer_text=f"bankc {bankc.__version__}")
    modules = {name: doc.Module.from_name(name) for name in public_modules()}
    for module in modules.values():
        page = out / f"{module.fullname.replace('.', '/')}.html"
        page.parent.mkdir(parents=True, exist_ok=True)
        page.write_text(render.html_module(module, modules), encoding="utf-8")
    (out / "index.html").write_text(render.html_index(modules), encoding="utf-8")
    (out / "search.js").write_text(render.search_index(modules), encoding="utf-8")
    return out / "index.html"


if __name__ == "__main__":
    print(build(Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT_OUT))

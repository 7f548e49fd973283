"""``REPORT.html``: one self-contained page per profile, from the text of ``REPORT.md``.

Figures are inlined (``data:`` URIs of a reduced copy, each linked to its full-size PNG beside the page),
and links to executed notebooks (``notebooks/<name>.ipynb``) point to their HTML renderings by nbconvert,
written beside them.
"""
from __future__ import annotations

import base64
import html as html_text
import io
import re
from pathlib import Path

from graspsr_lib.common.atomic import atomic_write_text

#: Inlined figures are reduced to at most this width (px) and stored as JPEG of this quality.
INLINE_MAX_WIDTH_PX, INLINE_JPEG_QUALITY = 1100, 82
_IMG = re.compile(r'<img src="(?P<src>[^"]+)" alt="(?P<alt>[^"]*)"\s*/?>')
_NOTEBOOK_LINK = re.compile(r'href="notebooks/(?P<name>[^"/]+)\.ipynb"')
_STYLE = ("body{font-family:sans-serif;max-width:72em;margin:auto;padding:0 1em}"
          "table{border-collapse:collapse;margin:0.5em 0;font-size:90%}"
          "td,th{border:1px solid #ccc;padding:2px 6px;vertical-align:top}th{background:#f3f3f3}"
          "img{max-width:100%}code{font-size:90%}")


def inline_image(path: Path) -> str:
    """A ``data:image/jpeg;base64,...`` URI of the image at ``path``, reduced to
    :data:`INLINE_MAX_WIDTH_PX` wide, transparency flattened on white."""
    from PIL import Image

    with Image.open(path) as image:
        image.load()
        if image.mode in ("RGBA", "LA", "P"):
            image = image.convert("RGBA")
            flat = Image.new("RGB", image.size, "white")
            flat.paste(image, mask=image.split()[-1])
            image = flat
        else:
            image = image.convert("RGB")
        if image.width > INLINE_MAX_WIDTH_PX:
            height = round(image.height * INLINE_MAX_WIDTH_PX / image.width)
            image = image.resize((INLINE_MAX_WIDTH_PX, height), Image.Resampling.LANCZOS)
        buffer = io.BytesIO()
        image.save(buffer, format="JPEG", quality=INLINE_JPEG_QUALITY, optimize=True)
    return "data:image/jpeg;base64," + base64.b64encode(buffer.getvalue()).decode("ascii")


def _inline_images(body: str, folder: Path) -> str:
    def replace(match: re.Match[str]) -> str:
        src = html_text.unescape(match["src"])
        path = folder / src
        if src.startswith(("data:", "http:", "https:")) or not path.is_file():
            return match[0]  # left as is: the browser check reports a missing image
        return (f'<a href="{match["src"]}"><img src="{inline_image(path)}" alt="{match["alt"]}" '
                f'loading="eager"></a>')
    return _IMG.sub(replace, body)


def render_notebooks(profile_dir: Path) -> list[Path]:
    """``notebooks/<name>.html`` (nbconvert's HTML export) for each executed ``notebooks/<name>.ipynb``
    of ``profile_dir`` whose rendering is missing or older; returns every rendering present."""
    folder = Path(profile_dir) / "notebooks"
    rendered = []
    for notebook in sorted(folder.glob("*.ipynb")):
        target = notebook.with_suffix(".html")
        if not target.is_file() or target.stat().st_mtime < notebook.stat().st_mtime:
            import nbformat
            from nbconvert import HTMLExporter

            body, _ = HTMLExporter(template_name="classic").from_notebook_node(nbformat.read(notebook, as_version=4))
            atomic_write_text(target, body)
        rendered.append(target)
    return rendered


def report_html(profile: str, markdown_text: str, profile_dir: Path) -> str:
    """The self-contained page of ``profile`` from ``markdown_text`` (REPORT.md) read against ``profile_dir``."""
    import mistune

    render = mistune.create_markdown(escape=False, plugins=["table"])
    body = _inline_images(render(markdown_text), Path(profile_dir))
    notebooks = Path(profile_dir) / "notebooks"
    body = _NOTEBOOK_LINK.sub(lambda m: f'href="notebooks/{m["name"]}.html"'
                              if (notebooks / f"{m['name']}.html").is_file() else m[0], body)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>graspsr results: {html_text.escape(profile)}</title><style>{_STYLE}</style></head>"
            "<body>\n" + body + "</body></html>\n")


def write_html(profile: str, markdown_text: str, profile_dir: Path) -> Path:
    """Render the executed notebooks, then write ``REPORT.html`` into ``profile_dir``; return its path."""
    render_notebooks(profile_dir)
    path = Path(profile_dir) / "REPORT.html"
    atomic_write_text(path, report_html(profile, markdown_text, profile_dir))
    return path

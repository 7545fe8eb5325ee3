"""
Report writing shared by the sweep and the replay: atomic JSON, NPZ and self-contained HTML.

A report directory is complete only when its ``summary.json`` exists: it is written last and
atomically (temporary file, then rename), so an interrupted run never leaves a summary that
looks complete.
"""

import base64
import contextlib
import html
import json
import math
import os
import tempfile

import numpy as np


class OutputError(OSError):
    """The output directory cannot be created or written."""


def prepare_out_dir(path: str) -> str:
    """Create ``path`` (and parents); remove a stale summary.json; check it is writable."""
    try:
        os.makedirs(path, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=path, prefix='.write-test-', delete=True)
        probe.close()
    except OSError as exc:
        raise OutputError(f'cannot write to output directory {path!r}: '
                          f'{exc.strerror or exc}') from None
    stale = os.path.join(path, 'summary.json')
    if os.path.exists(stale):
        os.remove(stale)
    return path


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f'not JSON serialisable: {type(obj).__name__}')


def _finite(obj):
    """Replace non-finite floats by None (JSON has no NaN or infinity)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = ''):
    """Yield a temporary path beside ``path``; rename it onto ``path`` if the block succeeds."""
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix='.tmp-', suffix=suffix)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)   # mkstemp makes 0600; reports are meant to be shared
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_text_atomic(path: str, text: str) -> None:
    """Write a text file through a temporary file and a rename."""
    with atomic_path(path) as tmp:
        with open(tmp, 'w', encoding='utf-8') as f:
            f.write(text)


def write_json_atomic(path: str, data) -> None:
    """Write JSON (NaN/inf as null) through a temporary file and a rename."""
    clean = _finite(json.loads(json.dumps(data, default=_json_default)))
    write_text_atomic(path, json.dumps(clean, indent=2) + '\n')


def write_npz(path: str, compressed: bool = True, **arrays) -> None:
    """NPZ (compressed by default) through a temporary file and a rename."""
    with atomic_path(path, '.npz') as tmp:
        (np.savez_compressed if compressed else np.savez)(tmp, **arrays)


class Markup(str):
    """
    Mark a string as HTML this package wrote itself.

    Only a ``Markup`` is embedded as it is; every other value a report puts on a page goes
    through :func:`escape` (a topic named ``<b>x`` stays text).
    """


def escape(value) -> 'Markup':
    """Escape a value for HTML text or an attribute, unless it is already ``Markup``."""
    if isinstance(value, Markup):
        return value
    return Markup(html.escape(str(value), quote=True))


def img(png_bytes: bytes, alt: str) -> Markup:
    """Embed a PNG as a data URI in an <img> (the page needs no other file)."""
    data = base64.b64encode(png_bytes).decode('ascii')
    return Markup(f'<img alt="{escape(alt)}" src="data:image/png;base64,{data}">')


def table(header, rows) -> Markup:
    """Build an HTML table; every cell is escaped unless it is ``Markup``."""
    def cell(v):
        if isinstance(v, float):
            return f'{v:.4g}'
        return escape(v)
    head = ''.join(f'<th>{escape(h)}</th>' for h in header)
    body = ''.join('<tr>' + ''.join(f'<td>{cell(v)}</td>' for v in r) + '</tr>' for r in rows)
    return Markup(f'<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>')


STYLE = ('body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}'
         'table{border-collapse:collapse;margin:.6em 0}td,th{border:1px solid #bbb;'
         'padding:3px 8px;text-align:right}th{background:#eee}img{max-width:100%}'
         'pre{background:#f6f6f6;padding:8px;overflow-x:auto}.ok{color:#080}'
         '.bad{color:#b00}.note{color:#555;font-size:90%}'
         '.sx-figure{width:100%;margin:.4em 0 1.2em 0}')


def page(title: str, sections, head: str = '', tail: str = '') -> str:
    """
    Build a complete, self-contained HTML page from (heading, html) sections.

    Headings are escaped; a body is embedded as it is (the caller built it from escaped
    parts). ``head`` and ``tail``: markup for the end of <head> and of <body> (the plotting
    library, once).
    """
    parts = [f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
             f'<title>{escape(title)}</title><style>{STYLE}</style>{head}</head><body>'
             f'<h1>{escape(title)}</h1>']
    for heading, body in sections:
        parts.append(f'<h2>{escape(heading)}</h2>\n{body}')
    parts.append(f'{tail}</body></html>')
    return '\n'.join(parts)

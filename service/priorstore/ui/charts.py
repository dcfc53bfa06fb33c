"""Charts as inline SVG drawn on the server: no chart library, no script, nothing fetched.

Colours are presentation attributes (not `style`), so the pages' Content-Security-Policy
needs no 'unsafe-inline'. Every label is escaped.
"""

from collections.abc import Sequence

from markupsafe import Markup, escape

BAR = "#3b6ea8"
BAR_AFTER = "#c26b2b"
RETRACTED = "#b03a3a"
AXIS = "#666"
FONT = 'font-family="sans-serif" font-size="11"'


def _svg(width: int, height: int, body: list[str], label: str) -> Markup:
    return Markup(
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" role="img" aria-label="{escape(label)}">' + "".join(body) + "</svg>"
    )


def _short(value: float) -> str:
    """A bar's label: a count as a whole number, a probability to two places."""
    return str(int(value)) if float(value).is_integer() else f"{value:.2f}"


def bars(values: Sequence[float], labels: Sequence[str], label: str, top: float | None = None) -> Markup:
    """Vertical bars, one per value, each with its label below and its value above."""
    width, height, base, left = max(160, 44 * len(values) + 20), 170, 140, 10
    top = top if top is not None else max([*values, 1e-12])
    step = (width - 2 * left) / max(1, len(values))
    body = [f'<line x1="{left}" y1="{base}" x2="{width - left}" y2="{base}" stroke="{AXIS}"/>']
    for i, (value, name) in enumerate(zip(values, labels, strict=True)):
        h = 0.0 if top <= 0 else (base - 20) * max(0.0, value) / top
        x = left + i * step + step * 0.15
        body.append(
            f'<rect x="{x:.1f}" y="{base - h:.1f}" width="{step * 0.7:.1f}" height="{h:.1f}" fill="{BAR}">'
            f"<title>{escape(name)}: {value:.6g}</title></rect>"
            f'<text x="{x + step * 0.35:.1f}" y="{base - h - 4:.1f}" text-anchor="middle" {FONT}>'
            f"{_short(value)}</text>"
            f'<text x="{x + step * 0.35:.1f}" y="{base + 14}" text-anchor="middle" {FONT}>'
            f"{escape(name[:8])}</text>"
        )
    return _svg(width, height, body, label)


def histogram(counts: Sequence[int], edges: Sequence[str], label: str) -> Markup:
    """Bars for the bins of a histogram; `edges` names each bin."""
    return bars([float(c) for c in counts], list(edges), label)


def activity(
    starts: Sequence[int], applied: Sequence[int], retracted: Sequence[int], marker: int | None, label: str
) -> Markup:
    """Contributions applied (up) and retracted (down) per bucket of versions, with a line
    at the version the page reads (`marker`)."""
    width, height, mid, left = 640, 180, 100, 40
    peak = max([*applied, *retracted, 1])
    n = max(1, len(starts))
    step = (width - left - 10) / n
    body = [
        f'<line x1="{left}" y1="{mid}" x2="{width - 10}" y2="{mid}" stroke="{AXIS}"/>',
        f'<text x="4" y="20" {FONT}>{peak}</text><text x="4" y="{mid + 4}" {FONT}>0</text>',
    ]
    for i, (start, up, down) in enumerate(zip(starts, applied, retracted, strict=True)):
        x = left + i * step
        up_h, down_h = 80 * up / peak, 60 * down / peak
        body.append(
            f'<rect x="{x:.1f}" y="{mid - up_h:.1f}" width="{max(step - 1, 1):.1f}" height="{up_h:.1f}" '
            f'fill="{BAR}"><title>from version {start}: {up} applied</title></rect>'
        )
        if down:
            body.append(
                f'<rect x="{x:.1f}" y="{mid}" width="{max(step - 1, 1):.1f}" height="{down_h:.1f}" '
                f'fill="{RETRACTED}"><title>from version {start}: {down} retracted</title></rect>'
            )
    if starts:
        last = f"version {starts[-1]}" + ("+" if len(starts) > 1 and starts[1] - starts[0] > 1 else "")
        body.append(f'<text x="{left}" y="{height - 4}" {FONT}>version {starts[0]}</text>')
        body.append(f'<text x="{width - 10}" y="{height - 4}" text-anchor="end" {FONT}>{last}</text>')
    if marker is not None and starts:
        span = max(1, (starts[-1] - starts[0]) + (starts[1] - starts[0] if len(starts) > 1 else 1))
        x = left + (marker - starts[0] + 1) / span * (width - left - 10)  # right after `marker`
        body.append(
            f'<line x1="{x:.1f}" y1="10" x2="{x:.1f}" y2="{height - 20}" '
            'stroke="#222" stroke-dasharray="4 3"/>'
        )
    return _svg(width, height, body, label)


#: A move whose mean is below this gets no arrow: its head alone would blot the cell.
MIN_ARROW = 0.2
UNSEEN_CELL = "#e4e4e4"  # a free cell whose observation the prior has not seen
#: Arrow directions (dx, dy) of the moves the map draws, by action name.
ARROWS = {"N": (0, -1), "S": (0, 1), "E": (1, 0), "W": (-1, 0)}


def grid_map(
    blocked: Sequence[Sequence[bool]],
    means: dict[int, dict[str, float]],
    unseen: set[int],
    label: str,
    cell: int = 24,
) -> Markup:
    """A grid world with the prior's mean as arrows in each free cell (the paper's Figure 1):
    an arrow's length is the mean of its move (below `MIN_ARROW`, none); blocked cells are dark,
    and `unseen` ones (their observation has no counts: the pseudocount's mean) are shaded."""
    rows, cols = len(blocked), len(blocked[0])
    body = [
        '<defs><marker id="head" viewBox="0 0 6 6" refX="3" refY="3" markerWidth="3" markerHeight="3" '
        f'orient="auto"><path d="M0,0 L6,3 L0,6 z" fill="{BAR}"/></marker></defs>'
    ]
    for r in range(rows):
        for c in range(cols):
            x, y = c * cell, r * cell
            if blocked[r][c]:
                body.append(f'<rect x="{x}" y="{y}" width="{cell}" height="{cell}" fill="#333"/>')
                continue
            fill = UNSEEN_CELL if r * cols + c in unseen else "#fff"
            body.append(f'<rect x="{x}" y="{y}" width="{cell}" height="{cell}" fill="{fill}" stroke="#ddd"/>')
            cx, cy = x + cell / 2, y + cell / 2
            for move, p in means.get(r * cols + c, {}).items():
                dx, dy = ARROWS[move]
                if p < MIN_ARROW:
                    continue
                length = (cell / 2 - 1) * p
                body.append(
                    f'<line x1="{cx:.1f}" y1="{cy:.1f}" '
                    f'x2="{cx + dx * length:.1f}" y2="{cy + dy * length:.1f}" '
                    f'stroke="{BAR}" stroke-width="2" marker-end="url(#head)">'
                    f"<title>{move}: {p:.3f}</title></line>"
                )
    return _svg(cols * cell, rows * cell, body, label)

"""Checks on matplotlib figures shared by the figure tests (artists, not pixels)."""

from __future__ import annotations


def renderer(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def legends(fig) -> list:
    """Every legend of ``fig``: the figure's, each axes' own and those an axes holds as
    artists (a second legend in one axes), in drawing order."""
    from matplotlib.legend import Legend

    out = list(fig.legends)
    for ax in fig.axes:
        out += [c for c in ax.get_children() if isinstance(c, Legend) and c not in out]
    return out


def assert_legends_outside(fig) -> None:
    """Every legend of ``fig`` (figure or axes legend) lies outside every axes with data."""
    r = renderer(fig)
    all_legends = legends(fig)
    assert all_legends
    data_axes = [ax for ax in fig.axes if ax.axison and (ax.get_lines() or ax.collections)]
    for legend in all_legends:
        box = legend.get_window_extent(r)
        for ax in data_axes:
            assert not box.overlaps(ax.get_window_extent(r)), (legend.get_texts()[0].get_text(), ax.get_title())


def legend_texts(fig) -> list[str]:
    return [t.get_text() for legend in legends(fig) for t in legend.get_texts()]

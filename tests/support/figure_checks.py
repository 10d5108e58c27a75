"""Checks on matplotlib figures shared by the figure tests (artists, not pixels)."""

from __future__ import annotations


def renderer(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def assert_legends_outside(fig) -> None:
    """Every legend of ``fig`` (figure or axes legend) lies outside every axes with data."""
    r = renderer(fig)
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    assert legends
    data_axes = [ax for ax in fig.axes if ax.axison and (ax.get_lines() or ax.collections)]
    for legend in legends:
        box = legend.get_window_extent(r)
        for ax in data_axes:
            assert not box.overlaps(ax.get_window_extent(r)), (legend.get_texts()[0].get_text(), ax.get_title())


def legend_texts(fig) -> list[str]:
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    return [t.get_text() for legend in legends for t in legend.get_texts()]

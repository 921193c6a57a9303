# Copyright 2026 dynarray_ros developers
# Licensed under the Apache License, Version 2.0
"""
Draw ``docs/figures/data_flow.png``: the runtime data flow and the import layers of dynarray_ros.

Run: ``python docs/figures/data_flow.py [output.png]`` (matplotlib only; no package import).
"""

from pathlib import Path
import sys

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

# colour of each layer (the same in both panels)
COLOURS = {'ros': '#d9e8fb', 'vision': '#fde2c8', 'acoustics': '#d5f0d5', 'audio': '#e8e0f5',
           'core': '#eeeeee', 'calibration': '#fbd9e5', 'simulation': '#fff6bf', 'evaluation': '#d9f3f3',
           'cli': '#d9e8fb', 'topic': '#ffffff'}
BOX_H = 0.62


def box(ax, x, y, w, text, layer, h=BOX_H, bold=False):
    """Draw a rounded box centred at (x, y) of width w; return its (left, right, bottom, top)."""
    ax.add_patch(FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle='round,pad=0.02,rounding_size=0.08',
                                facecolor=COLOURS[layer], edgecolor='#555555',
                                linewidth=1.4 if bold else 0.8, linestyle='--' if layer == 'topic' else '-'))
    ax.text(x, y, text, ha='center', va='center', fontsize=7.6, weight='bold' if bold else 'normal')
    return (x - w / 2, x + w / 2, y - h / 2, y + h / 2)


def arrow(ax, p, q, label='', colour='#333333'):
    ax.add_patch(FancyArrowPatch(p, q, arrowstyle='-|>', mutation_scale=9, color=colour, linewidth=0.9,
                                 shrinkA=2, shrinkB=2))
    if label:
        ax.text((p[0] + q[0]) / 2, (p[1] + q[1]) / 2 + 0.12, label, ha='center', va='bottom', fontsize=6.4,
                color='#333333', style='italic')


def chain(ax, y, items, x0, dx, layer):
    """Draw boxes left to right joined by arrows; return the x of each box."""
    xs = []
    for i, (text, w) in enumerate(items):
        x = x0 + i * dx
        box(ax, x, y, w, text, layer)
        if i:
            arrow(ax, (xs[-1] + items[i - 1][1] / 2, y), (x - w / 2, y))
        xs.append(x)
    return xs


def data_flow(ax):
    ax.set_xlim(0, 17.2)
    ax.set_ylim(0, 8.2)
    ax.axis('off')
    ax.set_title('Runtime data flow (one box per module; colour = layer)', fontsize=10, loc='left')
    # inputs
    box(ax, 1.1, 6.9, 1.9, 'image_raw,\ncamera_info', 'topic')
    box(ax, 1.1, 4.3, 1.9, 'odom', 'topic')
    box(ax, 1.1, 1.7, 1.9, 'audio\n(PointCloud2)', 'topic')
    # camera lane: mic_localizer node -> MicLocalizer
    box(ax, 3.35, 6.9, 1.95, 'ros.mic_localizer\n(node, codecs)', 'ros', bold=True)
    arrow(ax, (2.05, 6.9), (2.38, 6.9))
    cam = [('image_encoding\n(decode, Bayer)', 1.7), ('fiducial_detection\n(ids, corners)', 1.75),
           ('marker_pose\n+ uncertainty', 1.6), ('mic_tracking\n(gate, moves, fuse)', 1.75)]
    xs = chain(ax, 6.9, cam, 5.45, 2.05, 'vision')
    arrow(ax, (4.32, 6.9), (xs[0] - 0.85, 6.9))
    ax.text(xs[0] - 0.9, 7.45, 'vision.mic_localization.MicLocalizer', fontsize=7.4, weight='bold')
    box(ax, 14.2, 6.9, 1.9, 'microphones\n(MarkerArray)', 'topic')
    arrow(ax, (xs[-1] + 0.875, 6.9), (13.25, 6.9))
    # audio lane: source_localizer node -> SourceLocalizer
    box(ax, 3.35, 1.7, 1.95, 'ros.source_localizer\n(node, codecs)', 'ros', bold=True)
    arrow(ax, (2.05, 1.7), (2.38, 1.7))
    aud = [('stream_inclusion\n(mics known now)', 1.75), ('gcc_phat\n(every pair)', 1.45),
           ('spatial_likelihood\n(cells x pairs)', 1.75), ('evidence_grid\n(log-odds)', 1.5),
           ('source_extraction\n+ refinement', 1.75)]
    xs_a = chain(ax, 1.7, aud, 5.45, 2.0, 'acoustics')
    arrow(ax, (4.32, 1.7), (xs_a[0] - 0.875, 1.7))
    ax.text(xs_a[0] - 0.9, 2.25, 'acoustics.source_localization.SourceLocalizer', fontsize=7.4, weight='bold')
    box(ax, 15.9, 1.7, 2.2, 'source, sources,\nevidence_grid', 'topic')
    arrow(ax, (xs_a[-1] + 0.875, 1.7), (14.8, 1.7))
    # microphone positions into the audio lane; odometry into both nodes
    box(ax, 8.4, 4.3, 3.1, 'core.microphone: robot mics (pose)\n+ wireless mics -> KnownMicrophone', 'core')
    arrow(ax, (14.2, 6.59), (9.95, 4.45), 'sightings')
    arrow(ax, (2.05, 4.3), (6.85, 4.3), 'core.geometry.PoseBuffer')
    arrow(ax, (1.9, 4.6), (3.0, 6.59))
    arrow(ax, (8.4, 3.99), (xs_a[0], 2.01))
    box(ax, 12.3, 4.3, 2.6, 'floor_reflection\n(direct + floor-image energy)', 'acoustics')
    arrow(ax, (xs_a[2] + 0.6, 2.01), (11.6, 3.99), 'pair tables')
    arrow(ax, (12.9, 3.99), (xs_a[-1], 2.01), 'mirror test')
    box(ax, 6.6, 0.45, 4.6, 'audio: packet layout (codec), stream health (stamps)', 'audio')
    arrow(ax, (3.3, 1.39), (4.3, 0.76))


LAYERS = [  # (name, row, left, width, one-line role), rows from the top
    ('ros', 0, 0.0, 2.95, 'nodes, codecs,\nnode base'),
    ('cli', 0, 3.05, 2.95, 'evaluate,\ncalibrate_camera'),
    ('evaluation', 1, 0.0, 6.0, "the paper's experiments, scenes"),
    ('simulation', 2, 0.0, 6.0, 'room acoustics, camera renderer, scenario'),
    ('calibration', 3, 3.05, 2.95, 'board, intrinsics,\nfocal refinement'),
    ('acoustics', 3.5, 0.0, 2.95, 'GCC-PHAT, evidence,\nsources'),
    ('vision', 4, 3.05, 2.95, 'images to\nmicrophone positions'),
    ('audio', 4.5, 0.0, 2.95, 'packets, capture\nclock, stream health'),
    ('core', 5.5, 0.0, 6.0, 'geometry, grid, array file, settings, diagnostics'),
]


def layers(ax):
    ax.set_xlim(-0.2, 6.2)
    ax.set_ylim(7.2, -0.9)
    ax.axis('off')
    ax.set_title('Import layers: each imports only what is below it', fontsize=10, loc='left')
    for name, row, x, w, role in LAYERS:
        box(ax, x + w / 2, row, w, f'{name}: {role}' if w > 3 else f'{name}\n{role}', name,
            h=0.8 if w < 3 else 0.6, bold=True)
    ax.text(3.0, 6.35, 'vision and acoustics never import each other;\nonly ros imports rclpy or message '
            'packages;\nruntime layers (core .. calibration) never\nimport simulation or evaluation',
            ha='center', va='top', fontsize=7.4)


def main(argv):
    out = Path(argv[1]) if len(argv) > 1 else Path(__file__).with_name('data_flow.png')
    fig = plt.figure(figsize=(16, 6.2))
    data_flow(fig.add_axes([0.0, 0.0, 0.72, 1.0]))
    layers(fig.add_axes([0.73, 0.0, 0.27, 0.94]))
    fig.savefig(out, dpi=110)
    print(f'wrote {out}')


if __name__ == '__main__':
    main(sys.argv)

"""Figures of the workspace and replay reports (matplotlib, headless Agg backend)."""

import io

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

MAX_SCATTER = 25_000   # points drawn per 3-D cloud: enough to see the shape, fast to render


def _subsample(n, rng, k=MAX_SCATTER):
    return np.arange(n) if n <= k else np.sort(rng.choice(n, size=k, replace=False))


def save(fig, path):
    """Write a PNG and close the figure; returns the PNG bytes (for embedding)."""
    buf = io.BytesIO()
    fig.savefig(buf, format='png', dpi=110, bbox_inches='tight')
    plt.close(fig)
    data = buf.getvalue()
    with open(path, 'wb') as f:
        f.write(data)
    return data


def workspace_cloud(p_ee_m, title, path, seed=0):
    """
    Draw Fig 3: the EE workspace as a 3-D point cloud and its three projections [mm].

    The 3-D view colours the points by height (a cloud of one colour reads as a flat blot);
    the projections are point densities on 5 mm cells, so the envelope's outline and its
    hollows show whatever the viewing angle; the bounding box is drawn in each.
    """
    from matplotlib.colors import LogNorm
    idx = _subsample(len(p_ee_m), np.random.default_rng(seed))
    p = p_ee_m[idx] * 1000.0
    full = p_ee_m * 1000.0
    lo, hi = full.min(axis=0), full.max(axis=0)
    fig = plt.figure(figsize=(12, 9.6))
    ax = fig.add_subplot(2, 2, 1, projection='3d')
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=2.0, alpha=0.6, c=p[:, 2], cmap='viridis',
               linewidths=0, depthshade=True)
    ax.set_xlabel('x [mm]')
    ax.set_ylabel('y [mm]')
    ax.set_zlabel('z [mm]')
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-9)))
    ax.set_title('3-D (colour: z)', fontsize=10)
    for k, (a, b, i, j) in enumerate((('x', 'y', 0, 1), ('y', 'z', 1, 2), ('x', 'z', 0, 2))):
        ax = fig.add_subplot(2, 2, k + 2)
        bins = [max(1, int(np.ceil((hi[i] - lo[i]) / 5.0))),
                max(1, int(np.ceil((hi[j] - lo[j]) / 5.0)))]
        h = ax.hist2d(full[:, i], full[:, j], bins=bins, cmap='viridis', norm=LogNorm(),
                      cmin=1)
        ax.add_patch(plt.Rectangle((lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], fill=False,
                                   lw=1, ls='--', color='tab:red'))
        ax.set_xlabel(f'{a} [mm]')
        ax.set_ylabel(f'{b} [mm]')
        ax.set_aspect('equal', adjustable='datalim')
        ax.set_title(f'{a.upper()}-{b.upper()} projection: {hi[i] - lo[i]:.0f} x '
                     f'{hi[j] - lo[j]:.0f} mm', fontsize=10)
        fig.colorbar(h[3], ax=ax, shrink=0.8, label='grid points per 5 mm cell')
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return save(fig, path)


def index_cloud(p_ee_m, values, label, title, path, seed=0):
    """Fig 4: the index coloured over the EE positions [mm]."""
    idx = _subsample(len(p_ee_m), np.random.default_rng(seed))
    p = p_ee_m[idx] * 1000.0
    fig = plt.figure(figsize=(6.8, 5.2))
    ax = fig.add_subplot(projection='3d')
    sc = ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.6, c=values[idx], cmap='viridis',
                    linewidths=0, vmin=0.0, vmax=1.0)
    fig.colorbar(sc, ax=ax, shrink=0.7, label=label)
    ax.set_xlabel('x [mm]')
    ax.set_ylabel('y [mm]')
    ax.set_zlabel('z [mm]')
    ax.set_title(title, fontsize=10)
    return save(fig, path)


def iso_planes(p_ee_m, values, label, path, levels=(0.2, 0.44, 0.7), tol=0.01, seed=0):
    """Fig 5: points whose index is within ``tol`` of each level, in the X-Y, Y-Z, X-Z planes."""
    rng = np.random.default_rng(seed)
    p = p_ee_m * 1000.0
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    planes = (('x', 'y', 0, 1), ('y', 'z', 1, 2), ('x', 'z', 0, 2))
    colours = plt.cm.plasma(np.linspace(0.1, 0.85, len(levels)))
    for level, colour in zip(levels, colours):
        sel = np.flatnonzero(np.abs(values - level) <= tol)
        sel = sel[_subsample(len(sel), rng, 8000)]
        for ax, (a, b, i, j) in zip(axes, planes):
            ax.scatter(p[sel, i], p[sel, j], s=0.5, color=colour, alpha=0.6,
                       label=f'{label} = {level:g} ± {tol:g}')
    for ax, (a, b, _, _) in zip(axes, planes):
        ax.set_xlabel(f'{a} [mm]')
        ax.set_ylabel(f'{b} [mm]')
        ax.set_aspect('equal', adjustable='datalim')
        ax.set_title(f'{a.upper()}-{b.upper()} plane', fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc='lower center', ncol=len(levels), markerscale=12,
                   frameon=False)
    fig.subplots_adjust(bottom=0.22)
    return save(fig, path)


def histogram(values, label, gci, path, threshold=0.44):
    """Histogram of an index with the GCI (its mean) and the 0.44 threshold marked."""
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    ax.hist(values, bins=60, range=(0, 1), color='tab:blue', alpha=0.8)
    ax.axvline(gci, color='tab:red', lw=2, label=f'GCI (mean) = {gci:.3f}')
    ax.axvline(threshold, color='k', ls='--', lw=1, label=f'{threshold}')
    ax.set_xlabel(label)
    ax.set_ylabel('grid points')
    ax.legend()
    return save(fig, path)


def replay_timeline(series, index_name, threshold, path):
    """
    Draw, per handle, the full-J manipulability and the warning index over time.

    The time the warning index spends below the threshold is shaded. ``series``: handle ->
    (t [s], manipulability, warning index).
    """
    fig, axes = plt.subplots(len(series), 1, figsize=(11, 2.8 * len(series)), sharex=True,
                             squeeze=False)
    for ax, (handle, (t, manip, v)) in zip(axes[:, 0], series.items()):
        ax.plot(t, manip, lw=0.6, label='manipulability (full J)')
        if index_name != 'manipulability':
            ax.plot(t, v, lw=0.6, label=index_name)
        ax.axhline(threshold, color='tab:red', ls='--', lw=1,
                   label=f'warning: {index_name} < {threshold}')
        if len(t):
            ax.fill_between(t, 0, 1, where=v < threshold, color='tab:red', alpha=0.15,
                            transform=ax.get_xaxis_transform(), step='post')
        ax.set_ylabel(handle)
        ax.set_ylim(0, 1)
        ax.legend(loc='upper right', fontsize=8)
    axes[-1, 0].set_xlabel('time [s]')
    fig.tight_layout()
    return save(fig, path)


def replay_paths(paths, clouds, path, seed=0):
    """
    Draw the hand (EE) paths in 3-D over a faint cloud of each handle's reachable workspace.

    ``clouds``: handle -> reachable positions [m] (or one array for all handles, or None).
    """
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection='3d')
    if clouds is not None and not isinstance(clouds, dict):
        clouds = {h: clouds for h in list(paths)[:1]}
    rng = np.random.default_rng(seed)
    colours = {h: f'C{k}' for k, h in enumerate(paths)}
    for h, cloud in (clouds or {}).items():
        if cloud is not None and len(cloud):
            idx = _subsample(len(cloud), rng, 6000)
            c = cloud[idx] * 1000
            ax.scatter(c[:, 0], c[:, 1], c[:, 2], s=0.3, alpha=0.08,
                       c=colours.get(h, 'grey'), linewidths=0)
    for handle, p in paths.items():
        if len(p):
            step = max(1, len(p) // 20000)
            q = p[::step] * 1000
            ax.plot(q[:, 0], q[:, 1], q[:, 2], lw=0.7, label=handle, color=colours[handle])
    ax.set_xlabel('x [mm]')
    ax.set_ylabel('y [mm]')
    ax.set_zlabel('z [mm]')
    ax.legend()
    return save(fig, path)


def replay_histograms(indices, path):
    """Histograms of the three indices per handle."""
    names = ('manipulability', 'translational', 'rotational')
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for ax, name in zip(axes, names):
        for handle, d in indices.items():
            if len(d[name]):
                ax.hist(d[name], bins=50, range=(0, 1), alpha=0.5, label=handle)
        ax.set_xlabel(name)
        ax.legend()
    fig.tight_layout()
    return save(fig, path)


def occupied_cells(points_m, i, j, cell_m):
    """
    Return the lower corners [m] of the distinct cells the points occupy in the (i, j) plane.

    Cells are cell_m x cell_m; one 1-D unique over integer keys (a 2-D ``np.unique(axis=0)``
    of a million points takes ~0.4 s).
    """
    ij = np.floor(points_m[:, [i, j]] / cell_m).astype(np.int64)
    lo = ij.min(axis=0)
    ij -= lo
    span = int(ij[:, 1].max()) + 1
    keys = np.unique(ij[:, 0] * span + ij[:, 1])
    return (np.stack([keys // span, keys % span], axis=1) + lo) * cell_m


def occupancy_grids(point_sets, i, j, cell_m):
    """
    Rasterise point sets onto one grid of (cell_m x cell_m) cells of the (i, j) plane.

    Returns ([boolean image of shape (n_j, n_i) per set: True where a point lies], the
    grid's lower corner [m]).
    """
    keys = [np.floor(p[:, [i, j]] / cell_m).astype(np.int64) for p in point_sets]
    filled = [k for k in keys if len(k)]
    if not filled:
        return [np.zeros((1, 1), bool) for _ in keys], np.zeros(2)
    lo = np.min([k.min(axis=0) for k in filled], axis=0)
    hi = np.max([k.max(axis=0) for k in filled], axis=0)
    images = []
    for k in keys:
        image = np.zeros((hi[1] - lo[1] + 1, hi[0] - lo[0] + 1), bool)
        if len(k):
            image[k[:, 1] - lo[1], k[:, 0] - lo[0]] = True
        images.append(image)
    return images, lo * cell_m


def replay_coverage(reachable_m, paths, voxel_m, path):
    """
    Draw each handle's coverage: its reachable cells in grey, the visited cells in colour.

    One row per handle (each has its own reachable workspace: the handles are mirrored),
    top (x-y) and side (y-z) views. ``reachable_m``: handle -> reachable positions [m] (one
    array is taken as every handle's). Visited cells outside the reachable ones are red.
    """
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch
    handles = list(paths)
    if not isinstance(reachable_m, dict):
        reachable_m = {h: reachable_m for h in handles}
    fig, axes = plt.subplots(len(handles), 2, figsize=(12, 4.6 * len(handles)), squeeze=False)
    empty = np.zeros((0, 3))
    for row, h in enumerate(handles):
        colour = f'C{row}'
        cmap = ListedColormap(['white', '#d9d9d9', colour, 'tab:red'])
        reach = reachable_m.get(h)
        reach = empty if reach is None else reach
        visited = paths[h] if len(paths[h]) else empty
        for ax, (i, j, a, b) in zip(axes[row], ((0, 1, 'x', 'y'), (1, 2, 'y', 'z'))):
            (reach_img, visit_img), lo = occupancy_grids([reach, visited], i, j, voxel_m)
            image = reach_img.astype(np.int8)
            image[visit_img & reach_img] = 2
            image[visit_img & ~reach_img] = 3
            n_j, n_i = image.shape
            extent = (lo[0] * 1000, (lo[0] + n_i * voxel_m) * 1000,
                      lo[1] * 1000, (lo[1] + n_j * voxel_m) * 1000)
            ax.imshow(image, origin='lower', extent=extent, cmap=cmap, vmin=-0.5, vmax=3.5,
                      interpolation='nearest')
            ax.set_xlabel(f'{a} [mm]')
            ax.set_ylabel(f'{b} [mm]')
            ax.set_title(f'{h}: {a.upper()}-{b.upper()} view', fontsize=10)
            ax.legend(handles=[Patch(color='#d9d9d9', label=f'reachable ({h})'),
                               Patch(color=colour, label=f'visited ({h})'),
                               Patch(color='tab:red', label='visited, not reachable')],
                      fontsize=8, loc='upper right')
    fig.suptitle(f'workspace coverage ({voxel_m * 1000:.0f} mm cells, projected)')
    fig.tight_layout()
    return save(fig, path)

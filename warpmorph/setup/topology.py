"""Mesh connectivity: connected components and the anchor of each."""

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


def face_components(faces, n_vertices):
    """Connected components over shared vertices.

    Returns
    -------
    vertex_label : (n,) int array, component of each vertex; -1 for vertices no face uses
    n_components : int
    """
    f = faces.shape[0]
    rows = np.repeat(np.arange(f), 3)
    incidence = sp.csr_matrix((np.ones(3 * f), (rows, faces.ravel())), shape=(f, n_vertices))
    adjacency = incidence.T @ incidence
    _, labels = connected_components(adjacency, directed=False)
    used = np.zeros(n_vertices, dtype=bool)
    used[faces.ravel()] = True
    # relabel the components that have faces 0..c-1, in order of their lowest vertex
    label_of_used = labels[used]
    _, first = np.unique(label_of_used, return_index=True)
    order = np.argsort(first)
    remap = np.full(labels.max() + 1, -1)
    remap[np.unique(label_of_used)[order]] = np.arange(order.size)
    vertex_label = np.where(used, remap[labels], -1)
    return vertex_label, order.size


def component_anchors(vertex_label, n_components, anchor):
    """One anchor vertex per component, shape (c,).

    The component of ``anchor`` is anchored there; every other component at
    its lowest-numbered vertex. An ``anchor`` that no face uses anchors nothing
    (it follows its linear path anyway).
    """
    anchors = np.full(n_components, -1, dtype=np.int64)
    used = np.flatnonzero(vertex_label >= 0)
    labels = vertex_label[used]
    # lowest vertex of each component: first occurrence in increasing index order
    _, first = np.unique(labels, return_index=True)
    anchors[np.unique(labels)] = used[first]
    if vertex_label[anchor] >= 0:
        anchors[vertex_label[anchor]] = anchor
    return anchors

"""Arrow arrays of Rerun components built in columns, for what the SDK converts with a Python loop.

Each function returns the array the SDK's own converter returns for the same data (compared in
tests/test_recording.py), and the recorder hands it to the archetype as is.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pyarrow as pa
import rerun as rr

__all__ = ["STRIP_TYPE", "line_strips", "annotation_context"]

# The Arrow type of a LineStrip2D batch (list of fixed-size lists of 2 float32), as the SDK builds it.
STRIP_TYPE = rr.components.LineStrip2DBatch([[[0.0, 0.0], [1.0, 1.0]]]).as_arrow_array().type


def line_strips(points: np.ndarray) -> pa.Array:
    """(K, M, 2) -> the Arrow array of K line strips of M points each.

    The same array the SDK builds from the (K, M, 2) numpy array, without its Python loop
    over the K strips (60 000 trail segments per chunk at N = 1000): offsets 0, M, 2M, ...
    over the flat float32 points.
    """
    k, m = points.shape[0], points.shape[1]
    flat = pa.array(np.ascontiguousarray(points, dtype=np.float32).reshape(-1), pa.float32())
    inner = pa.FixedSizeListArray.from_arrays(flat, type=STRIP_TYPE.value_type)
    return pa.ListArray.from_arrays(pa.array(np.arange(0, k * m + 1, m, dtype=np.int32)), inner, type=STRIP_TYPE)


def annotation_context(names: Sequence[str], colors: np.ndarray) -> pa.Array:
    """The AnnotationContext component of class i = (id i, label names[i], opaque colour colors[i]).

    The same Arrow array the SDK builds from ``ClassDescription`` objects (no keypoints), built
    in columns: the SDK's route loops over the classes in Python and casts, and that cast's first
    use imports ``pyarrow.compute`` (0.08 s of CPU, more than the paper scene's whole recording).
    Colours are packed 0xRRGGBBAA, the Color component's own encoding.
    """
    t = rr.components.AnnotationContextBatch._ARROW_DATATYPE
    elem_t = t.value_type  # struct<class_id, class_description>
    desc_t = elem_t.field("class_description").type  # struct<info, keypoint_annotations, keypoint_connections>
    n = len(names)
    c = np.asarray(colors, dtype=np.uint32).reshape(n, 3)
    rgba = (c[:, 0] << 24) | (c[:, 1] << 16) | (c[:, 2] << 8) | 0xFF
    ids = pa.array(np.arange(n, dtype=np.uint16), pa.uint16())
    info = pa.StructArray.from_arrays([ids, pa.array(list(names), pa.string()), pa.array(rgba, pa.uint32())],
                                      fields=list(desc_t.field("info").type))
    no_keypoints = [pa.ListArray.from_arrays(pa.array(np.zeros(n + 1, np.int32)), pa.array([], f.type.value_type),
                                             type=f.type) for f in list(desc_t)[1:]]
    desc = pa.StructArray.from_arrays([info, *no_keypoints], fields=list(desc_t))
    elem = pa.StructArray.from_arrays([ids, desc], fields=list(elem_t))
    return pa.ListArray.from_arrays(pa.array([0, n], pa.int32()), elem, type=t)

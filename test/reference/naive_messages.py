"""Slow, obviously correct message codecs to check dftc_ros.nodes.conversions against.

One ``struct`` call per value, straight from the PointCloud2 definition (ROS message docs):
point ``i`` of row ``r`` starts at byte ``r * row_step + i * point_step``, field ``f`` at
``f.offset`` inside it, in the byte order ``is_bigendian`` says.
"""

import struct

import numpy as np

_STRUCT_CODES = {1: 'b', 2: 'B', 3: 'h', 4: 'H', 5: 'i', 6: 'I', 7: 'f', 8: 'd'}


def decode_cloud(message, names):
    """Return the named fields of every point as an (N, K) float64 array, one value at a time."""
    order = '>' if message.is_bigendian else '<'
    by_name = {field.name: field for field in message.fields}
    data = bytes(message.data)
    rows = []
    for row in range(message.height):
        for column in range(message.width):
            start = row * message.row_step + column * message.point_step
            values = []
            for name in names:
                field = by_name[name]
                code = order + _STRUCT_CODES[field.datatype]
                values.append(struct.unpack_from(code, data, start + field.offset)[0])
            rows.append(values)
    return np.array(rows, dtype=np.float64).reshape(-1, len(names))


def encode_cloud(points, names, code='f', bigendian=False, padding=0, row_padding=0, height=1):
    """Pack (N, K) values point by point with ``struct``; return the pieces of a PointCloud2.

    Args:
        points: (N, K) floats, N divisible by ``height``.
        names: K field names.
        code: struct code of every field (``'f'`` FLOAT32, ``'d'`` FLOAT64).
        bigendian: byte order.
        padding: bytes of zeros after each point.
        row_padding: bytes of zeros after each row.
        height: number of rows.

    Returns:
        dict with fields (list of (name, offset, datatype)), point_step, row_step, width,
        height, data (bytes), is_bigendian.

    """
    order = '>' if bigendian else '<'
    size = struct.calcsize(code)
    datatype = {'f': 7, 'd': 8}[code]
    point_step = size * len(names) + padding
    width = len(points) // height
    row_step = point_step * width + row_padding
    chunks = []
    for row in range(height):
        for column in range(width):
            for value in points[row * width + column]:
                chunks.append(struct.pack(order + code, float(value)))
            chunks.append(b'\0' * padding)
        chunks.append(b'\0' * row_padding)
    return {
        'fields': [(name, index * size, datatype) for index, name in enumerate(names)],
        'point_step': point_step, 'row_step': row_step, 'width': width, 'height': height,
        'data': b''.join(chunks), 'is_bigendian': bigendian,
    }

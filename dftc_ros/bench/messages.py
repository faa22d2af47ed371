"""``dftc bench messages``: cost of the ROS message conversions, fast path against naive.

Measured side by side in one run (medians over ``--repeats``):

* PointCloud2 build for 5k / 50k / 500k points: ``conversions.points_to_cloud`` (numpy writes
  into one ``array.array``, finite check included) against the usual hand-written message with
  ``ndarray.tobytes()`` assigned to ``data`` (no checks; with ``ROS_PYTHON_CHECK_FIELDS=1``
  that assignment checks every byte in Python) and against a per-point ``struct.pack`` loop
  (what ``sensor_msgs_py.point_cloud2.create_cloud`` does).
* PointCloud2 parse: ``conversions.cloud_to_points`` (all checks included) against a per-point
  ``struct.unpack_from`` loop (``read_points`` style).
* ``shape_msgs/Mesh`` build for a 50k-vertex, 100k-triangle torus: slot writes against the
  generated constructors.
* In-process delivery through a real publisher and subscriber (one private context, one
  SingleThreadedExecutor): from ``publish()`` to the subscriber callback, for a 100k-point
  cloud (issue 6's target is 100k dense vertices at >= 100 Hz) and for the 50k Mesh.
* The serialized fast path (issue 10, :mod:`dftc_ros.nodes.codec`): serializing a cloud with
  the numpy codec against building the message and ``serialize_message``; parsing the bytes
  with ``np.frombuffer`` against ``deserialize_message`` + ``cloud_to_array``; delivery as
  bytes (``publish(bytes)`` to a ``raw=True`` subscription, parse included) against the
  message object; and one loop cycle between the nodes (every object's state out, forces
  back) as one scene message each way against one message per object each way.
* Wake-up (issue 10): taking one scene message through an executor round against a wait set
  of its own subscription (what the executables' fast phases do), and one ``/clock``
  publication as a message object against 12 CDR bytes.
"""

import argparse
import os
import statistics
import struct
import sys
import time
from typing import Callable, Dict, List

import numpy as np

DESCRIPTION = 'PointCloud2 / Mesh build, parse and in-process delivery: fast path vs naive.'


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this benchmark's options."""
    parser.add_argument('--sizes', type=int, nargs='+', default=[5_000, 50_000, 500_000],
                        help='cloud sizes in points (default: 5000 50000 500000)')
    parser.add_argument('--repeats', type=int, default=15,
                        help='timed repetitions of each fast measurement (default: 15)')
    parser.add_argument('--naive-limit', type=float, default=3.0,
                        help='seconds of naive work allowed per measurement; fewer '
                             'repetitions are taken above it (default: 3)')
    parser.add_argument('--delivery-points', type=int, default=100_000,
                        help='points of the delivered cloud (default: 100000)')
    parser.add_argument('--mesh-vertices', type=int, default=50_000,
                        help='vertices of the Mesh (default: 50000)')
    parser.add_argument('--loop-objects', type=int, default=4,
                        help='objects of the loop-cycle comparison (default: 4)')
    parser.add_argument('--loop-vertices', type=int, default=500,
                        help='coarse vertices per object there (default: 500)')


def _median_ms(function: Callable[[], object], repeats: int, budget_s: float = 1e9) -> float:
    """Median wall time of ``function()`` in ms; fewer repeats once ``budget_s`` is spent."""
    times: List[float] = []
    spent = 0.0
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        function()
        elapsed = time.perf_counter() - start
        times.append(elapsed)
        spent += elapsed
        if spent > budget_s:
            break
    return 1e3 * statistics.median(times)


def _naive_cloud_bytes(points: np.ndarray) -> bytes:
    pack = struct.Struct('<fff').pack
    return b''.join(pack(x, y, z) for x, y, z in points.tolist())


def _naive_cloud_parse(message) -> np.ndarray:
    unpack = struct.Struct('<fff').unpack_from
    data = bytes(message.data)
    step = message.point_step
    return np.array([unpack(data, i * step) for i in range(message.width)]).reshape(-1, 3)


def torus(vertex_count: int):
    """Return a closed torus grid with about ``vertex_count`` vertices.

    Returns:
        vertices (V, 3) float64 metres (major radius 0.3 m, minor 0.1 m) and faces (2V, 3)
        int64.

    """
    around = max(3, int(round(np.sqrt(vertex_count * 2.0))))
    tube = max(3, vertex_count // around)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, around, endpoint=False),
                       np.linspace(0, 2 * np.pi, tube, endpoint=False), indexing='ij')
    ring = 0.3 + 0.1 * np.cos(v)
    vertices = np.column_stack((ring.ravel() * np.cos(u.ravel()),
                                ring.ravel() * np.sin(u.ravel()), 0.1 * np.sin(v.ravel())))
    i, j = np.meshgrid(np.arange(around), np.arange(tube), indexing='ij')
    a = i * tube + j
    b = ((i + 1) % around) * tube + j
    c = ((i + 1) % around) * tube + (j + 1) % tube
    d = i * tube + (j + 1) % tube
    faces = np.concatenate((np.column_stack((a.ravel(), b.ravel(), c.ravel())),
                            np.column_stack((a.ravel(), c.ravel(), d.ravel()))))
    return vertices, faces


def _cloud_rows(sizes, repeats, naive_limit) -> List[Dict[str, float]]:
    from dftc_ros.nodes import conversions as conv

    header = conv.make_header('world', 0)
    rows = []
    for size in sizes:
        points = (np.random.default_rng(size).random((size, 3)) - 0.5)
        fast_build = _median_ms(lambda: conv.points_to_cloud(points, header), repeats)

        def tobytes_build():  # the usual hand-written way: same message, no checks
            message = conv.PointCloud2(
                header=header, height=1, width=size, is_bigendian=False, point_step=12,
                row_step=12 * size, is_dense=True,
                fields=[conv.PointField(name=name, offset=4 * index, count=1,
                                        datatype=conv.PointField.FLOAT32)
                        for index, name in enumerate('xyz')])
            message.data = points.astype(np.float32).tobytes()
            return message

        bytes_build = _median_ms(tobytes_build, repeats)
        naive_build = _median_ms(lambda: _naive_cloud_bytes(points), repeats, naive_limit)
        message = conv.points_to_cloud(points, header)
        fast_parse = _median_ms(lambda: conv.cloud_to_points(message), repeats)
        naive_parse = _median_ms(lambda: _naive_cloud_parse(message), repeats, naive_limit)
        rows.append({'points': size, 'fast_build': fast_build, 'tobytes_build': bytes_build,
                     'naive_build': naive_build, 'fast_parse': fast_parse,
                     'naive_parse': naive_parse})
    return rows


def _mesh_row(vertex_count, repeats, naive_limit) -> Dict[str, float]:
    from dftc_ros.nodes import conversions as conv

    vertices, faces = torus(vertex_count)
    fast = _median_ms(lambda: conv.mesh_topology(vertices, faces), max(3, repeats // 3))
    naive = _median_ms(lambda: conv.mesh_topology(vertices, faces, fast=False),
                       max(3, repeats // 3), naive_limit)
    return {'vertices': len(vertices), 'triangles': len(faces), 'fast': fast, 'naive': naive}


def _delivery(points_count, vertex_count, repeats) -> Dict[str, float]:
    """Publish to an in-process subscriber; median times from publish() to the callback."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import PointCloud2
    from shape_msgs.msg import Mesh

    from dftc_ros.nodes import conversions as conv
    from dftc_ros.nodes import qos

    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    nodes = [Node('dftc_bench_source', context=context),
             Node('dftc_bench_sink', context=context)]
    for node in nodes:
        executor.add_node(node)
    prefix = f'dftc_bench_{os.getpid()}'  # private topics: concurrent runs do not mix
    arrivals: List[float] = []
    received: List[object] = []

    def on_message(message):
        arrivals.append(time.perf_counter())
        received.append(message)

    results: Dict[str, float] = {}
    try:
        cloud_pub = nodes[0].create_publisher(PointCloud2, prefix + '/cloud',
                                              qos.dense_cloud_qos())
        mesh_pub = nodes[0].create_publisher(Mesh, prefix + '/mesh', qos.state_qos())
        nodes[1].create_subscription(PointCloud2, prefix + '/cloud', on_message,
                                     qos.dense_cloud_qos())
        nodes[1].create_subscription(Mesh, prefix + '/mesh', on_message, qos.state_qos())
        deadline = time.monotonic() + 10.0
        while (cloud_pub.get_subscription_count() < 1 or mesh_pub.get_subscription_count() < 1):
            if time.monotonic() > deadline:
                raise RuntimeError('in-process subscriber was not discovered within 10 s')
            executor.spin_once(timeout_sec=0.05)

        def deliver(publisher, message):
            """Return (seconds inside publish(), seconds from publish() to the callback)."""
            arrivals.clear()
            received.clear()
            start = time.perf_counter()
            publisher.publish(message)
            published = time.perf_counter()
            limit = time.monotonic() + 10.0
            while not arrivals:
                if time.monotonic() > limit:
                    raise RuntimeError('message not delivered within 10 s')
                executor.spin_once(timeout_sec=0.01)
            return published - start, arrivals[0] - start

        points = np.random.default_rng(1).random((points_count, 3))
        header = conv.make_header('world', 0)
        cloud = conv.points_to_cloud(points, header)
        for _ in range(3):
            deliver(cloud_pub, cloud)  # warm-up: allocations, first-sample paths
        timings = [deliver(cloud_pub, cloud) for _ in range(max(3, repeats))]
        publish_only = [publish for publish, _ in timings]
        latencies = [latency for _, latency in timings]
        cycles = []
        for _ in range(max(3, repeats)):
            start = time.perf_counter()
            deliver(cloud_pub, conv.points_to_cloud(points, header))
            conv.cloud_to_points(received[0], expected_count=points_count)
            cycles.append(time.perf_counter() - start)
        results['cloud_points'] = points_count
        results['cloud_delivery'] = 1e3 * statistics.median(latencies)
        results['cloud_publish'] = 1e3 * statistics.median(publish_only)
        results['cloud_cycle'] = 1e3 * statistics.median(cycles)
        vertices, faces = torus(vertex_count)
        mesh = conv.mesh_topology(vertices, faces)
        deliver(mesh_pub, mesh)
        mesh_times = [deliver(mesh_pub, mesh)[1] for _ in range(3)]
        results['mesh_vertices'] = len(vertices)
        results['mesh_delivery'] = 1e3 * statistics.median(mesh_times)
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    return results


def _codec_rows(sizes, repeats) -> List[Dict[str, float]]:
    """Serialize / parse one cloud: numpy codec against message object + rclpy."""
    from dftc_ros.nodes import codec
    from dftc_ros.nodes import conversions as conv
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    rows = []
    for size in sizes:
        points = np.random.default_rng(size).random((size, 3)) - 0.5
        header = conv.make_header('world', 1)
        writer = codec.CloudWriter(codec.DENSE_LAYOUT, size, 'world')

        def fast_serialize():
            writer.floats[:] = points
            return writer.serialize(1)

        message_serialize = _median_ms(
            lambda: serialize_message(conv.points_to_cloud(points, header)), repeats)
        data = fast_serialize()
        reader = codec.CloudReader(codec.DENSE_LAYOUT, size)
        rows.append({
            'points': size, 'message_serialize': message_serialize,
            'codec_serialize': _median_ms(fast_serialize, repeats),
            'message_parse': _median_ms(lambda: conv.cloud_to_points(
                deserialize_message(data, PointCloud2), expected_count=size), repeats),
            'codec_parse': _median_ms(lambda: reader.parse(data), repeats)})
    return rows


def _fast_delivery(points_count, objects, vertices, repeats) -> Dict[str, float]:
    """In-process delivery: bytes + raw subscription against message objects."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import PointCloud2

    from dftc_ros.nodes import codec
    from dftc_ros.nodes import conversions as conv
    from dftc_ros.nodes import qos
    from dftc_ros.nodes.scene_messages import SceneForcesReader, SceneForcesWriter
    from dftc_ros.nodes.scene_messages import SceneRows, SceneStateReader, SceneStateWriter

    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    source = Node('dftc_bench_fast_source', context=context)
    sink = Node('dftc_bench_fast_sink', context=context)
    for node in (source, sink):
        executor.add_node(node)
    prefix = f'dftc_bench_fast_{os.getpid()}'
    got: List[object] = []
    results: Dict[str, float] = {}
    try:
        def endpoint(name, raw, profile):
            publisher = source.create_publisher(PointCloud2, f'{prefix}/{name}', profile)
            sink.create_subscription(PointCloud2, f'{prefix}/{name}', got.append, profile,
                                     raw=raw)
            return publisher

        object_pubs = [endpoint(f'object{k}', False, qos.state_qos()) for k in range(objects)]
        answer_pubs = [endpoint(f'answer{k}', False, qos.state_qos()) for k in range(objects)]
        dense_obj = endpoint('dense_obj', False, qos.dense_cloud_qos())
        dense_raw = endpoint('dense_raw', True, qos.dense_cloud_qos())
        scene_pub = endpoint('scene_state', True, qos.state_qos())
        forces_pub = endpoint('scene_forces', True, qos.state_qos())
        everything = object_pubs + answer_pubs + [dense_obj, dense_raw, scene_pub, forces_pub]
        limit = time.monotonic() + 10.0
        while any(p.get_subscription_count() < 1 for p in everything):
            if time.monotonic() > limit:
                raise RuntimeError('in-process subscribers were not discovered within 10 s')
            executor.spin_once(timeout_sec=0.05)

        def wait(count):
            limit = time.monotonic() + 10.0
            while len(got) < count:
                if time.monotonic() > limit:
                    raise RuntimeError('message not delivered within 10 s')
                executor.spin_once(timeout_sec=0.01)

        def timed(function):
            times = []
            for index in range(max(3, repeats) + 2):
                got.clear()
                start = time.perf_counter()
                function()
                if index >= 2:  # two warm-up rounds
                    times.append(time.perf_counter() - start)
            return 1e3 * statistics.median(times)

        points = np.random.default_rng(3).random((points_count, 3))
        header = conv.make_header('world', 1)
        writer = codec.CloudWriter(codec.DENSE_LAYOUT, points_count, 'world')
        reader = codec.CloudReader(codec.DENSE_LAYOUT, points_count)

        def dense_as_message():
            dense_obj.publish(conv.points_to_cloud(points, header))
            wait(1)
            conv.cloud_to_points(got[0], expected_count=points_count)

        def dense_as_bytes():
            writer.floats[:] = points
            dense_raw.publish(writer.serialize(1))
            wait(1)
            reader.parse(got[0])

        results['dense_points'] = points_count
        results['dense_message'] = timed(dense_as_message)
        results['dense_bytes'] = timed(dense_as_bytes)
        rows = SceneRows(list(range(objects)), [vertices] * objects)
        rng = np.random.default_rng(4)
        positions = [rng.random((vertices, 3)) for _ in range(objects)]
        velocities = [rng.random((vertices, 3)) for _ in range(objects)]
        state_writer, forces_writer = (SceneStateWriter(rows, 'world'),
                                       SceneForcesWriter(rows, 'world'))
        state_reader, forces_reader = SceneStateReader(rows), SceneForcesReader(rows)

        def per_object_cycle():
            for k, publisher in enumerate(object_pubs):
                publisher.publish(conv.state_to_cloud(positions[k], velocities[k], header))
            wait(objects)
            states = [conv.cloud_to_state(m, expected_count=vertices) for m in got]
            got.clear()
            for k, publisher in enumerate(answer_pubs):
                publisher.publish(conv.forces_to_cloud(states[k][0], velocities[k], header,
                                                       dtype=np.float64))
            wait(objects)
            for message in got:
                conv.cloud_to_forces(message, expected_count=vertices)

        def scene_cycle():
            scene_pub.publish(state_writer.serialize(1, positions, velocities))
            wait(1)
            state_reader.parse(got[0])
            got.clear()
            forces_pub.publish(forces_writer.serialize(1, velocities))
            wait(1)
            forces_reader.parse(got[0])

        results['loop_objects'] = objects
        results['loop_vertices'] = vertices
        results['loop_per_object'] = timed(per_object_cycle)
        results['loop_scene'] = timed(scene_cycle)
    finally:
        for node in (source, sink):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)
    return results


def _wakeup(repeats: int, extra_publishers: int = 12) -> Dict[str, float]:
    """Executor round against a one-subscription wait set, and /clock message against bytes.

    One in-process source and sink; the sink node also owns ``extra_publishers`` idle
    publishers (a node's per-object topics: each brings its QoS event handlers into every
    executor round). Times (ms, medians): publish a 1-point scene message and take it in the
    sink's callback through ``SingleThreadedExecutor.spin_once``, or through
    :class:`dftc_ros.nodes.fast_spin.SubscriptionWait` + ``take_pending``; and one /clock
    publication as a message object against :func:`dftc_ros.nodes.codec.clock_bytes`.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2

    from dftc_ros.nodes import codec, qos
    from dftc_ros.nodes import conversions as conv
    from dftc_ros.nodes.fast_spin import SubscriptionWait
    from dftc_ros.nodes.node_support import take_pending

    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    source = Node('dftc_bench_wake_source', context=context)
    sink = Node('dftc_bench_wake_sink', context=context)
    executor.add_node(sink)
    prefix = f'dftc_bench_wake_{os.getpid()}'
    got: List[object] = []
    try:
        publisher = source.create_publisher(PointCloud2, f'{prefix}/state', qos.state_qos())
        subscription = sink.create_subscription(PointCloud2, f'{prefix}/state', got.append,
                                                qos.state_qos(), raw=True)
        for k in range(extra_publishers):
            sink.create_publisher(PointCloud2, f'{prefix}/idle{k}', qos.state_qos())
        clock = source.create_publisher(Clock, f'{prefix}/clock', qos.clock_qos())
        limit = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1:
            if time.monotonic() > limit:
                raise RuntimeError('in-process subscriber not discovered within 10 s')
            executor.spin_once(timeout_sec=0.05)
        writer = codec.CloudWriter(codec.STATE_LAYOUT, 1, 'world')
        data = writer.serialize(1)
        waiter = SubscriptionWait(subscription, context)

        def through_executor():
            got.clear()
            publisher.publish(data)
            while not got:
                executor.spin_once(timeout_sec=1.0)

        def through_wait_set():
            publisher.publish(data)
            while take_pending(subscription) is None:
                waiter.wait(1.0)

        count = max(50, 20 * repeats)
        return {'extra_publishers': extra_publishers,
                'executor': _median_ms(through_executor, count),
                'wait_set': _median_ms(through_wait_set, count),
                'clock_message': _median_ms(lambda: clock.publish(conv.clock_message(12345)),
                                            count),
                'clock_bytes': _median_ms(lambda: clock.publish(codec.clock_bytes(12345)),
                                          count)}
    finally:
        executor.remove_node(sink)
        for node in (source, sink):
            node.destroy_node()
        executor.shutdown(timeout_sec=1.0)
        rclpy.try_shutdown(context=context)


def run(args: argparse.Namespace) -> int:
    """Run every measurement and print one table per group."""
    load = os.getloadavg()[0]
    print(f'dftc bench messages: python {sys.version.split()[0]}, numpy {np.__version__}, '
          f'{os.cpu_count()} cpus, load average {load:.2f} at start'
          + (' (machine busy: figures are pessimistic)' if load > 0.5 else ''))
    print(f'medians of {args.repeats} repetitions (naive paths: fewer above '
          f'{args.naive_limit:g} s)\n')

    rows = _cloud_rows(args.sizes, args.repeats, args.naive_limit)
    print('PointCloud2 x y z float32, ms            build                         parse')
    print(f'{"points":>9} {"fast":>9} {"tobytes":>9} {"naive":>9} {"naive/fast":>10}'
          f' {"fast":>9} {"naive":>9} {"naive/fast":>10}')
    for row in rows:
        print(f'{row["points"]:>9} {row["fast_build"]:9.3f} {row["tobytes_build"]:9.3f} '
              f'{row["naive_build"]:9.1f} {row["naive_build"] / row["fast_build"]:9.0f}x '
              f'{row["fast_parse"]:9.3f} {row["naive_parse"]:9.1f} '
              f'{row["naive_parse"] / row["fast_parse"]:9.0f}x')

    mesh = _mesh_row(args.mesh_vertices, args.repeats, args.naive_limit)
    print(f'\nshape_msgs/Mesh, {mesh["vertices"]} vertices + {mesh["triangles"]} triangles: '
          f'fast {mesh["fast"]:.1f} ms, naive constructors {mesh["naive"]:.1f} ms '
          f'({mesh["naive"] / mesh["fast"]:.1f}x)')

    delivery = _delivery(args.delivery_points, args.mesh_vertices, args.repeats)
    cycle = delivery['cloud_cycle']
    print('\nin-process delivery (one executor, publish() -> subscriber callback):')
    print(f'  PointCloud2 {delivery["cloud_points"]} points: {delivery["cloud_delivery"]:.2f} '
          f'ms (publish() alone {delivery["cloud_publish"]:.2f} ms)')
    print(f'  build + publish + deliver + parse: {cycle:.2f} ms -> at most {1e3 / cycle:.0f} '
          f'Hz on one core (issue 6 target: 100k vertices at >= 100 Hz)')
    print(f'  shape_msgs/Mesh {delivery["mesh_vertices"]} vertices: '
          f'{delivery["mesh_delivery"]:.1f} ms')

    print('\nserialized fast path (numpy CDR codec, dftc_ros.nodes.codec), ms')
    print(f'{"points":>9} {"serialize: message":>19} {"codec":>8} {"saving":>7}'
          f' {"parse: message":>15} {"codec":>8} {"saving":>7}')
    for row in _codec_rows(args.sizes, args.repeats):
        print(f'{row["points"]:>9} {row["message_serialize"]:19.3f} '
              f'{row["codec_serialize"]:8.3f} '
              f'{row["message_serialize"] / row["codec_serialize"]:6.1f}x '
              f'{row["message_parse"]:15.3f} {row["codec_parse"]:8.3f} '
              f'{row["message_parse"] / row["codec_parse"]:6.1f}x')
    fast = _fast_delivery(args.delivery_points, args.loop_objects, args.loop_vertices,
                          args.repeats)
    print(f'\nin-process, build + publish + deliver + parse, {fast["dense_points"]} dense '
          f'points: message {fast["dense_message"]:.2f} ms, bytes + raw subscription '
          f'{fast["dense_bytes"]:.2f} ms '
          f'({fast["dense_message"] / fast["dense_bytes"]:.1f}x saving)')
    print(f'one loop cycle, {fast["loop_objects"]} objects x {fast["loop_vertices"]} coarse '
          f'vertices (state out, forces back): one message per object each way '
          f'{fast["loop_per_object"]:.2f} ms, one scene message each way '
          f'{fast["loop_scene"]:.2f} ms '
          f'({fast["loop_per_object"] / fast["loop_scene"]:.1f}x saving)')
    wake = _wakeup(args.repeats)
    print(f'\nwake-up on one scene message (in-process, the sink node with '
          f'{wake["extra_publishers"]} idle publishers): executor spin_once '
          f'{1e3 * wake["executor"]:.0f} us, one-subscription wait set + take '
          f'{1e3 * wake["wait_set"]:.0f} us ({wake["executor"] / wake["wait_set"]:.1f}x saving)')
    print(f'/clock publication: message object {1e3 * wake["clock_message"]:.1f} us, CDR '
          f'bytes {1e3 * wake["clock_bytes"]:.1f} us '
          f'({wake["clock_message"] / wake["clock_bytes"]:.1f}x saving)')
    return 0


def main(argv=None) -> int:
    """Run as ``python -m dftc_ros.bench.messages``."""
    parser = argparse.ArgumentParser(description=DESCRIPTION)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())

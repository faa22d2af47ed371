"""``dftc bench ping_pong``: where one loop message's time goes between two processes.

Two processes play the loop's exchange at our message sizes: the *pinger* publishes a
serialized ``scene_state``-sized PointCloud2 (``--state-points``, 56 bytes a point) and waits
for a ``scene_forces``-sized answer (40 bytes a point) that the *echo* process publishes as
soon as it took and decoded the state (:class:`dftc_ros.nodes.codec.CloudReader`, as the
nodes do). Every stage is timed on the machine-wide monotonic clock; the echo carries its
own times back in the answer's points, so one round splits into:

* ``publish``: ``publisher.publish(bytes)`` returning (serialized, rclpy -> rcl -> DDS);
* ``deliver``: from the end of that publish to the receiver's wait returning (transport,
  delivery into the reader's history, and the wake-up of the waiting thread; negative when
  the receiver wakes before the publish call returned), and ``wake_from_start``: from the
  start of the publish call to that wake-up;
* ``take``: ``take_message`` of the raw bytes; ``decode``: the codec's parse;
* ``encode``: the answer's codec serialization (echo only);
* ``cpu``: CPU seconds of each whole process (every thread: DDS's too) per round, and
  ``switches``: voluntary context switches of all its threads per round (each a thread
  going to sleep and being woken again: a figure the machine's load hardly changes).

Variants (``--variants``, each ``wait/transport/publication``), run interleaved (every
variant once per round, ``--rounds`` rounds) and reported as medians over the rounds of each
round's medians:

* wait: ``block`` (a one-subscription wait set, what ``fast_spin.SubscriptionWait`` does),
  ``poll`` (try ``take`` for up to ``--poll-us`` before blocking: no futex wake-up when the
  answer comes within that), ``executor`` (``SingleThreadedExecutor.spin_once``);
* transport: ``FASTDDS_BUILTIN_TRANSPORTS`` of both processes (``DEFAULT``: shared memory
  and UDPv4, ``SHM``, ``UDPv4``);
* publication: ``RMW_FASTRTPS_PUBLICATION_MODE`` (``SYNCHRONOUS``, ``ASYNCHRONOUS``);
* reliability (optional fourth part): ``R`` RELIABLE both ends (the default), ``BE``
  BEST_EFFORT both ends (what :func:`dftc_ros.nodes.qos.loop_qos` gives the loop), ``BER``
  RELIABLE writers and BEST_EFFORT readers.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from typing import Dict, List

import numpy as np

DESCRIPTION = "Two-process ping-pong at the loop message sizes: where each message's time goes."

WAITS = ('block', 'poll', 'executor')
TRANSPORTS = ('DEFAULT', 'SHM', 'UDPv4')
PUBLICATIONS = ('SYNCHRONOUS', 'ASYNCHRONOUS')
RELIABILITIES = ('R', 'BE', 'BER')
DEFAULT_VARIANTS = ('block/DEFAULT/SYNCHRONOUS', 'poll/DEFAULT/SYNCHRONOUS',
                    'executor/DEFAULT/SYNCHRONOUS', 'block/DEFAULT/ASYNCHRONOUS',
                    'block/SHM/SYNCHRONOUS', 'block/UDPv4/SYNCHRONOUS',
                    'poll/UDPv4/SYNCHRONOUS')
STAGES = ('round_trip', 'state_publish', 'state_wake_from_start', 'state_deliver', 'echo_take',
          'echo_decode',
          'echo_encode', 'forces_publish', 'forces_deliver', 'ping_take', 'ping_decode',
          'ping_cpu', 'echo_cpu', 'ping_switches', 'echo_switches')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add this benchmark's options."""
    parser.add_argument('--variants', nargs='+', default=list(DEFAULT_VARIANTS),
                        help='wait/transport/publication triples (default: '
                             + ' '.join(DEFAULT_VARIANTS) + ')')
    parser.add_argument('--state-points', type=int, default=370,
                        help='points of the state message (default: 370, the default scene)')
    parser.add_argument('--rounds', type=int, default=3,
                        help='interleaved rounds over the variants (default: 3)')
    parser.add_argument('--count', type=int, default=400,
                        help='timed exchanges per variant and round (default: 400)')
    parser.add_argument('--poll-us', type=float, default=300.0,
                        help='longest spin-poll before blocking, wait "poll" (default: 300)')
    parser.add_argument('--work-us', type=float, default=0.0,
                        help='busy work (us) the echo does per state before answering, the '
                             'collision query stand-in (default: 0)')
    parser.add_argument('--role', choices=('ping', 'echo'), default=None,
                        help=argparse.SUPPRESS)
    parser.add_argument('--wait', choices=WAITS, default='block', help=argparse.SUPPRESS)
    parser.add_argument('--prefix', default='dftc_ping', help=argparse.SUPPRESS)


class _Endpoint:
    """One side: a node, a raw subscription with its wait set, a publisher, a wait mode."""

    def __init__(self, name: str, listen: str, speak: str, wait: str, poll_s: float):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import ReliabilityPolicy
        from sensor_msgs.msg import PointCloud2

        from dftc_ros.nodes import qos
        from dftc_ros.nodes.fast_spin import SubscriptionWait

        rclpy.init()
        self.node = rclpy.create_node(name)
        self.got: List[bytes] = []
        reading, writing = qos.state_qos(), qos.state_qos()
        if os.environ.get('DFTC_PING_QOS') in ('BE', 'BER'):
            reading.reliability = ReliabilityPolicy.BEST_EFFORT
        if os.environ.get('DFTC_PING_QOS') == 'BE':
            writing.reliability = ReliabilityPolicy.BEST_EFFORT
        self.sub = self.node.create_subscription(PointCloud2, listen, self.got.append,
                                                 reading, raw=True)
        self.pub = self.node.create_publisher(PointCloud2, speak, writing)
        self.waiter = SubscriptionWait(self.sub, self.node.context)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.wait_mode = wait
        self.poll_s = poll_s

    def connected(self) -> bool:
        return self.pub.get_subscription_count() > 0 and self.sub.get_publisher_count() > 0

    def _take(self):
        with self.sub.handle:
            taken = self.sub.handle.take_message(self.sub.msg_type, True)
        return None if taken is None else taken[0]

    def receive(self, timeout_s: float):
        """Return (bytes or None, wait-returned time, taken time)."""
        if self.wait_mode == 'executor':
            self.got.clear()
            end = time.monotonic() + timeout_s
            while not self.got and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=timeout_s)
            now = time.monotonic()
            return (self.got[0] if self.got else None), now, now
        if self.wait_mode == 'poll':
            end = time.monotonic() + self.poll_s
            while True:
                data = self._take()
                now = time.monotonic()
                if data is not None:
                    return data, now, now
                if now >= end:
                    break
        ready = self.waiter.wait(timeout_s)
        woke = time.monotonic()
        data = self._take() if ready else None
        return data, woke, time.monotonic()

    def close(self):
        import rclpy

        self.executor.remove_node(self.node)
        self.node.destroy_node()
        rclpy.try_shutdown()


def _context_switches() -> int:
    """Return the voluntary context switches (sleeps) of every thread of this process so far."""
    total = 0
    for task in os.listdir('/proc/self/task'):
        try:
            with open(f'/proc/self/task/{task}/status') as handle:
                for line in handle:
                    if line.startswith('voluntary_ctxt_switches'):
                        total += int(line.split()[1])
        except OSError:
            pass  # a thread that ended meanwhile
    return total


WARMUP = 50


def _busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def _echo(args) -> int:
    from dftc_ros.nodes import codec

    side = _Endpoint('dftc_ping_echo', f'{args.prefix}/state', f'{args.prefix}/forces',
                     args.wait, args.poll_us * 1e-6)
    reader = codec.CloudReader(codec.STATE_LAYOUT, args.state_points)
    writer = codec.CloudWriter(codec.FORCE_LAYOUT, args.state_points, 'world')
    writer.floats[:] = 0.0
    last_publish = last_encode = 0.0
    cpu = time.process_time()
    switches = {}
    try:
        while True:
            data, woke, taken = side.receive(5.0)
            if data is None:
                break  # the pinger is gone
            stamp, _, floats, _ = reader.parse(data)
            if stamp in (WARMUP + 1, WARMUP + args.count + 1):
                switches[stamp] = _context_switches()
            decoded = time.monotonic()
            _busy(args.work_us * 1e-6)
            now_cpu = time.process_time()
            writer.floats[0, :6] = (woke, taken, decoded, last_publish, now_cpu - cpu,
                                    last_encode)
            cpu = now_cpu
            before = time.monotonic()
            message = writer.serialize(stamp)
            encoded = time.monotonic()
            side.pub.publish(message)
            last_publish = time.monotonic() - encoded
            last_encode = encoded - before
    finally:
        side.close()
    if len(switches) == 2:
        first, last = sorted(switches)
        print(json.dumps({'echo_switches': (switches[last] - switches[first]) / args.count}))
    return 0


def _ping(args) -> int:
    from dftc_ros.nodes import codec

    side = _Endpoint('dftc_ping_ping', f'{args.prefix}/forces', f'{args.prefix}/state',
                     args.wait, args.poll_us * 1e-6)
    writer = codec.CloudWriter(codec.STATE_LAYOUT, args.state_points, 'world')
    writer.floats[:] = 0.5
    reader = codec.CloudReader(codec.FORCE_LAYOUT, args.state_points)
    limit = time.monotonic() + 30.0
    while not side.connected():
        if time.monotonic() > limit:
            raise SystemExit('ping_pong: the echo process was not discovered within 30 s')
        time.sleep(0.01)
    time.sleep(0.3)
    rows: List[Dict[str, float]] = []
    warmup = WARMUP
    previous = None
    switches = []
    try:
        for k in range(warmup + args.count + 1):
            if k in (warmup, warmup + args.count):
                switches.append(_context_switches())
            cpu = time.process_time()
            started = time.monotonic()
            side.pub.publish(writer.serialize(k + 1))
            published = time.monotonic()
            data, woke, taken = side.receive(2.0)
            if data is None:
                raise SystemExit(f'ping_pong: no answer to exchange {k} within 2 s')
            _, _, answer, _ = reader.parse(data)
            decoded = time.monotonic()
            e_woke, e_taken, e_decoded, e_last_publish, e_cpu, e_last_encode = (
                answer[0].tolist())
            row = {'round_trip': decoded - started, 'state_publish': published - started,
                   'state_deliver': e_woke - published,
                   'state_wake_from_start': e_woke - started, 'echo_take': e_taken - e_woke,
                   'echo_decode': e_decoded - e_taken,
                   'forces_deliver': woke - e_decoded,
                   'ping_take': taken - woke, 'ping_decode': decoded - taken,
                   'ping_cpu': time.process_time() - cpu, 'echo_cpu': e_cpu}
            if previous is not None:
                # the echo reports its previous publish now: charge it to that exchange
                # (and its encode: both sit between its decode and this side's wake-up)
                previous['forces_publish'] = e_last_publish
                previous['echo_encode'] = e_last_encode
                previous['forces_deliver'] -= e_last_publish + e_last_encode
                if k > warmup:
                    rows.append(previous)
            previous = row
    finally:
        side.close()
    result = {stage: statistics.median(r[stage] for r in rows)
              for stage in STAGES if stage in rows[0]}
    result['ping_switches'] = (switches[1] - switches[0]) / args.count
    print(json.dumps(result))
    return 0


def _variant_env(variant: str, prefix: str = 'x') -> Dict[str, str]:
    parts = variant.split('/')
    wait, transport, publication = parts[:3]
    reliability = parts[3] if len(parts) > 3 else 'R'
    if len(parts) > 4 or wait not in WAITS or transport not in TRANSPORTS or (
            publication not in PUBLICATIONS) or reliability not in RELIABILITIES:
        raise SystemExit(f'ping_pong: variant {variant!r} is not wait/transport/publication'
                         f'[/reliability] with wait in {WAITS}, transport in {TRANSPORTS}, '
                         f'publication in {PUBLICATIONS}, reliability in {RELIABILITIES}')
    env = {'FASTDDS_BUILTIN_TRANSPORTS': transport,
           'RMW_FASTRTPS_PUBLICATION_MODE': publication, 'DFTC_PING_QOS': reliability}
    return env


def _run_variant(args, variant: str, round_index: int) -> Dict[str, float]:
    wait = variant.split('/')[0]
    prefix = f'dftc_ping_{os.getpid()}_{round_index}_{abs(hash(variant)) % 10 ** 6}'
    env = dict(os.environ, **_variant_env(variant, prefix))
    common = [sys.executable, '-m', 'dftc_ros.bench.ping_pong', '--wait', wait, '--prefix',
              prefix, '--state-points', str(args.state_points), '--count', str(args.count),
              '--poll-us', str(args.poll_us), '--work-us', str(args.work_us)]
    echo = subprocess.Popen(common + ['--role', 'echo'], env=env, stdout=subprocess.PIPE,
                            text=True)
    try:
        out = subprocess.run(common + ['--role', 'ping'], env=env, capture_output=True,
                             text=True, timeout=300)
    finally:
        echo_out = echo.communicate(timeout=30)[0]
    if out.returncode != 0:
        raise SystemExit(f'ping_pong: {variant} failed:\n{out.stdout}\n{out.stderr}')
    result = json.loads(out.stdout.strip().splitlines()[-1])
    result.update(json.loads(echo_out.strip().splitlines()[-1]))
    return result


def run(args: argparse.Namespace) -> int:
    """Run the variants interleaved and print a table of medians (us) per stage."""
    if args.role == 'echo':
        return _echo(args)
    if args.role == 'ping':
        return _ping(args)
    for variant in args.variants:
        _variant_env(variant)
    results: Dict[str, List[Dict[str, float]]] = {v: [] for v in args.variants}
    for r in range(args.rounds):
        order = args.variants[r % len(args.variants):] + args.variants[:r % len(args.variants)]
        for variant in order:
            results[variant].append(_run_variant(args, variant, r))
    print(f'ping_pong: {args.state_points} points ({56 * args.state_points} B state, '
          f'{40 * args.state_points} B answer), {args.count} exchanges x {args.rounds} '
          f'rounds, echo work {args.work_us:g} us, poll {args.poll_us:g} us; load '
          f"{os.getloadavg()[0]:.2f}; medians (us) over the rounds of each round's median")
    print('| stage | ' + ' | '.join(args.variants) + ' |')
    print('|---|' + '---|' * len(args.variants))
    for stage in STAGES:
        scale = 1.0 if stage.endswith('switches') else 1e6
        cells = [f'{scale * statistics.median(r[stage] for r in results[v]):.{int(scale == 1)}f}'
                 for v in args.variants]
        print(f'| {stage} | ' + ' | '.join(cells) + ' |')
    spread = [f'{1e6 * min(r["round_trip"] for r in results[v]):.0f}-'
              f'{1e6 * max(r["round_trip"] for r in results[v]):.0f}' for v in args.variants]
    print('| round_trip range | ' + ' | '.join(spread) + ' |')
    return 0


def main(argv=None) -> int:
    """Run from the command line."""
    parser = argparse.ArgumentParser(description=DESCRIPTION)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == '__main__':
    np.seterr(all='raise')
    sys.exit(main())

"""
The node boundary: guarded callbacks, the lifecycle and ``main``.

An exception in a callback gives zero heating and ERROR on /diagnostics; ``run`` does init, spin
and a clean shutdown with a safe last action, for one node or several in one process
(:mod:`scp_ros.cli.compose`).
"""
from __future__ import annotations

import contextlib
import gc
import math
import os
import signal
import sys
import threading
import time
import traceback
from typing import Any, Callable, Iterator, Sequence

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.lifecycle import LifecycleNodeMixin, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from .diagnostics import ERROR, PacedDiagnostics, WARN
from .shared_clock import share_clocks
from ..config.spec import ParamError

_stop_requested = threading.Event()
_exit_code = 0
# Keyword arguments for rclpy's Node of the nodes built inside :func:`node_options`.
_node_options: dict[str, Any] = {}


@contextlib.contextmanager
def node_options(**options: Any) -> Iterator[None]:
    """
    Give every :class:`GuardedNode` built inside this block these rclpy ``Node`` arguments.

    E.g. ``namespace`` and node-local ``cli_args``, so that the node classes, which take no
    arguments of their own, can be built several times in one process, once per namespace.
    """
    global _node_options
    saved = _node_options
    _node_options = {**saved, **options}
    try:
        yield
    finally:
        _node_options = saved


def request_stop(exit_code: int = 0) -> None:
    """
    End the node's spin loop after the current callback (then ``safe_stop`` runs).

    ``run`` returns the largest ``exit_code`` asked for. Callbacks use this instead of raising:
    the executor logs and swallows exceptions from callbacks.
    """
    global _exit_code
    _exit_code = max(_exit_code, int(exit_code))
    _stop_requested.set()


class GuardedNode(Node):
    """
    A node whose every callback is guarded at the node boundary.

    Every callback registered through ``create_subscription``, ``create_timer`` or
    ``create_service`` is guarded: rclpy's executors log and swallow a callback's exception,
    which would leave the node alive but doing nothing. Here an exception calls the node's
    :meth:`fault_output` (its own zero heating) at once, is logged with its traceback, is
    counted and shown as ERROR on /diagnostics (see :meth:`guard_status`, for
    ``GUARD_ERROR_HOLD`` s after the newest one, WARN with the count afterwards), and then,
    by the class's ``ON_CALLBACK_ERROR``:

    - ``'recover'``: the node keeps running; the next callback runs normally.
    - ``'exit'``: the spin loop ends after this callback, ``safe_stop`` runs and the process
      exits with code 1.
    """

    ON_CALLBACK_ERROR = 'recover'
    GUARD_ERROR_HOLD = 5.0   # s (monotonic): ERROR shown this long after the newest exception

    def __init__(self, node_name: str, **kwargs):
        if self.ON_CALLBACK_ERROR not in ('recover', 'exit'):
            raise ValueError("ON_CALLBACK_ERROR must be 'recover' or 'exit', "
                             f'got {self.ON_CALLBACK_ERROR!r}')
        self.callback_errors = 0
        self.callback_error = ''
        self._callback_error_at = -math.inf
        self.halted = False     # stopped: no callback acts any more (see halt)
        # overrides arrive declared, so SchemaParameters reads them through the public API
        declare = kwargs.pop('automatically_declare_parameters_from_overrides', True)
        super().__init__(node_name, **{**_node_options, **kwargs,
                                       'automatically_declare_parameters_from_overrides': False})
        if declare:
            self._declare_overrides()

    def _declare_overrides(self) -> None:
        """
        Declare every parameter override (params file, ``-p``) with the value it came with.

        As rclpy's ``automatically_declare_parameters_from_overrides``, but an empty list, which
        the params file parser leaves without a type, is declared untyped: rclpy refuses to
        declare it, and ``joints: []`` stopped every node with a traceback naming nothing.
        """
        for name, override in self._parameter_overrides.items():
            if not self.has_parameter(name):   # use_sim_time: declared by the time source
                untyped = override.type_ == Parameter.Type.NOT_SET
                self.declare_parameter(name, override.value,
                                       ParameterDescriptor(dynamic_typing=untyped),
                                       ignore_override=True)

    def create_subscription(self, msg_type, topic, callback, *args, **kwargs):
        return super().create_subscription(msg_type, topic,
                                           self.guard(callback, f"subscription '{topic}'"),
                                           *args, **kwargs)

    def create_timer(self, timer_period_sec, callback, *args, **kwargs):
        name = getattr(callback, '__qualname__', repr(callback))
        return super().create_timer(timer_period_sec, self.guard(callback, f'timer {name}'),
                                    *args, **kwargs)

    def create_service(self, srv_type, srv_name, callback, *args, **kwargs):
        return super().create_service(srv_type, srv_name,
                                      self.guard(callback, f"service '{srv_name}'"),
                                      *args, **kwargs)

    def guard(self, callback: Callable, where: str) -> Callable:
        """
        Wrap ``callback`` so that an exception goes to :meth:`callback_failed`.

        The exception does not reach the executor (a service answers with its response as it
        stands).
        """
        def guarded(*args):
            if self.halted:
                return args[-1] if len(args) >= 2 else None
            try:
                return callback(*args)
            except Exception as exc:  # noqa: BLE001 - the node boundary: nothing passes silently
                self.callback_failed(where, exc)
                return args[-1] if len(args) >= 2 else None
        guarded.__wrapped__ = callback
        return guarded

    def callback_failed(self, where: str, exc: BaseException) -> None:
        """Zero heating, log, count, ERROR on /diagnostics, then recover or stop (exit 1)."""
        self.callback_errors += 1
        self.callback_error = f'{where} raised {type(exc).__name__}: {exc}'
        self._callback_error_at = time.monotonic()
        action = 'recovering' if self.ON_CALLBACK_ERROR == 'recover' else 'stopping (exit 1)'
        logger = self.get_logger()
        try:
            self.fault_output()
        except Exception as inner:  # noqa: BLE001 - report both; the process must stay answerable
            logger.error(f'fault_output failed too: {type(inner).__name__}: {inner}')
        logger.error(f'{self.callback_error}; zero heating, {action}\n'
                     + ''.join(traceback.format_exception(exc)))
        if self.ON_CALLBACK_ERROR == 'exit':
            request_stop(1)
        diagnostics = getattr(self, 'diagnostics', None)
        try:
            if isinstance(diagnostics, PacedDiagnostics):
                diagnostics.now()
            else:
                self.publish_guard_diagnostics()
        except Exception as inner:  # noqa: BLE001 - the error is logged above in any case
            logger.error('diagnostics after the exception failed: '
                         f'{type(inner).__name__}: {inner}')

    def halt(self) -> None:
        """
        Let no callback act from now on: the node is being stopped.

        The events executor may still run an event queued before the node left it (a
        ``joint_states`` that arrived just before Ctrl-C): without this a controller stepped on
        it and sent heating after its last zero command.
        """
        self.halted = True

    def fault_output(self) -> None:
        """Send the node's safe output after an exception (zero heating); nothing by default."""

    def publish_guard_diagnostics(self) -> None:
        """For nodes without :class:`PacedDiagnostics`: publish their status now."""

    def guard_status(self, level: int, message: str) -> tuple[int, str]:
        """
        Return the node's (level, message) with callback exceptions folded in.

        ERROR with the exception text for ``GUARD_ERROR_HOLD`` s after the newest one, at least
        WARN after.
        """
        if not self.callback_errors:
            return level, message
        if time.monotonic() - self._callback_error_at <= self.GUARD_ERROR_HOLD:
            return ERROR, self.callback_error
        if level < WARN:
            return WARN, (f'{self.callback_errors} callback exception(s), '
                          f'last: {self.callback_error}')
        return level, message

    def guard_values(self) -> dict[str, Any]:
        return {'callback_errors': self.callback_errors,
                'last_callback_error': self.callback_error,
                'on_callback_error': self.ON_CALLBACK_ERROR}


class ManagedNode(LifecycleNodeMixin, GuardedNode):
    """
    A guarded lifecycle node whose heating output is allowed only while active.

    It is an ``rclpy.lifecycle`` node: ``ros2 lifecycle get/set`` and the ``lifecycle_msgs``
    services work on it.

    Parameters are declared and validated when the node is built, so a typo in a params file
    still stops it at start-up (exit 2). The transitions, as ros2_control and nav2 users expect:

    - configure: :meth:`configure` builds the node's core from its parameters (e.g. opens the
      port); a refusal (ParamError, ValueError, OSError) leaves it unconfigured, named on
      /diagnostics;
    - activate: heating allowed (:attr:`active`), :meth:`activate`;
    - deactivate: zero heating (:meth:`fault_output`);
    - cleanup, shutdown, error: zero heating, then :meth:`cleanup` (e.g. the port closed).

    ``<SECTION>.autostart`` (default true, as nav2's lifecycle manager does) makes :func:`run`
    configure and activate the node at once, so ``ros2 run`` and the scripts work as before;
    a failed configure then ends the process with code 2.
    """

    SECTION = ''   # the node's parameter section, which holds ``autostart``

    def __init__(self, node_name: str, **kwargs):
        GuardedNode.__init__(self, node_name, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self.configured = False
        self.transition_error = ''

    # -- what a managed node provides ----------------------------------------------------------
    def configure(self) -> None:
        """Build the core from the parameters; raise ParamError/ValueError/OSError to refuse."""

    def activate(self) -> None:
        """React to heating becoming allowed (a hook for subclasses; nothing by default)."""

    def cleanup(self) -> None:
        """Release what :meth:`configure` built (called with zero heating already sent)."""

    # -- state ---------------------------------------------------------------------------------
    @property
    def lifecycle_state(self) -> str:
        """'unconfigured', 'inactive', 'active' or 'finalized' (or a transition's label)."""
        return self._state_machine.current_state[1]

    @property
    def active(self) -> bool:
        return self.lifecycle_state == 'active'

    def lifecycle_status(self, level: int, message: str) -> tuple[int, str]:
        """(level, message) for /diagnostics: WARN with the reason while not active."""
        state = self.lifecycle_state
        if state == 'active':
            return level, message
        why = (f': {self.transition_error}'
               if self.transition_error and state == 'unconfigured' else '')
        return max(level, WARN), f'lifecycle {state}{why}: zero heating'

    def autostart(self) -> None:
        """Configure and activate when ``<SECTION>.autostart``; ParamError if configure fails."""
        if not self.get_parameter(f'{self.SECTION}.autostart').value:
            self.get_logger().info('autostart off: waiting in unconfigured '
                                   '(ros2 lifecycle set ... configure)')
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise ParamError(self.transition_error or f'{self.get_name()}: configure failed')
        if self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
            raise ParamError(self.transition_error or f'{self.get_name()}: activate failed')

    # -- rclpy's transition callbacks ----------------------------------------------------------
    def on_configure(self, state) -> TransitionCallbackReturn:
        try:
            self.configure()
        except (ParamError, ValueError, OSError) as exc:
            self.transition_error = f'configure refused: {exc}'
            self.get_logger().error(self.transition_error)
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:  # noqa: BLE001 - rclpy would turn it into a silent ERROR
            self.transition_error = f'configure raised {type(exc).__name__}: {exc}'
            self.get_logger().error(self.transition_error + '\n'
                                    + ''.join(traceback.format_exception(exc)))
            return TransitionCallbackReturn.ERROR
        self.configured = True
        self.transition_error = ''
        self.get_logger().info('configured')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        self.activate()
        self.get_logger().info('active: heating allowed')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.fault_output()
        self.get_logger().info('inactive: zero heating')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state) -> TransitionCallbackReturn:
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _release(self) -> None:
        self.fault_output()
        if self.configured:
            self.configured = False
            self.cleanup()


def _interrupt(signum, frame):
    # Only a flag: an exception raised from a signal handler can land anywhere (even in a
    # __del__, where Python swallows it) and the node would keep running.
    _stop_requested.set()


def own_arguments(args=None) -> list[str]:
    """
    Return the arguments outside ``--ros-args`` (without the program's name).

    What rcl cannot read in the ROS arguments (a params file that does not open, a bad remap)
    is a configuration error: exit 2 with rcl's message, not its traceback.
    """
    from rclpy.utilities import remove_ros_args
    try:
        return remove_ros_args(sys.argv if args is None else args)[1:]
    except RuntimeError as exc:     # rclpy's RCLInvalidROSArgsError
        print(f'[scp_ros] configuration error: {str(exc).split(", at /")[0]}', file=sys.stderr)
        raise SystemExit(2) from None


def refuse_arguments(name: str, doc: str, args=None) -> None:
    """
    Exit for a node that takes no arguments of its own but ROS's: its help, or a usage error.

    ``-h``/``--help``: ``doc`` and exit 0; anything else outside ``--ros-args``: exit 2 naming
    it (the node started and ignored it before).
    """
    rest = own_arguments(args)
    if not rest:
        return
    if rest[0] in ('-h', '--help'):
        print(f'usage: {name} [--ros-args [--params-file FILE] [-p NAME:=VALUE] ...]\n\n{doc}')
        raise SystemExit(0)
    print(f"{name}: unexpected arguments {' '.join(rest)}: a node's parameters go after "
          '--ros-args (--params-file FILE, -p NAME:=VALUE); --help for more', file=sys.stderr)
    raise SystemExit(2)


def run(node_factory: Callable[[], Node] | Sequence[Callable[[], Node]], args=None,
        stop_rank: Callable[[Node], int] | None = None) -> int:
    """
    Run one node, or several in one process: init, spin, then their safe stop; return the code.

    ``rclpy.init``, build each node (``node_factory``: one factory or a sequence of them, built
    and, when managed, started in that order), spin them all on one executor until Ctrl-C /
    SIGTERM, shutdown or a node's ``request_stop``, then stop them stage by stage: nodes of
    equal ``stop_rank(node)``, lowest first (default: the build order), each node's
    ``safe_stop()`` (e.g. zero heating); the nodes still running then spin 0.1 s, so they take
    those last messages (the bridge the controller's zero command, the recorder everything)
    before their own stop. Several nodes share one ``/clock`` subscription per clock topic
    (:func:`scp_ros.nodes.shared_clock.share_clocks`). Returns an exit code: 2 for a
    configuration error (message printed, no traceback), 1 for a crash or a guarded callback's
    exception in a node that exits on one (:class:`GuardedNode`), else what ``request_stop``
    asked for (0).
    """
    factories = [node_factory] if callable(node_factory) else list(node_factory)
    # rclpy's own handlers would shut the context down on SIGINT before the node could send its
    # last safe command; instead SIGINT and SIGTERM end the spin loop below.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    nodes: list[Node] = []
    code = 0
    # rclpy's C++ events executor: the Python SingleThreadedExecutor rebuilds its wait set in
    # Python on every spin and cost most of each lockstep cycle (profiled, commit 7c9d498: the
    # lockstep graph 4.6x -> 11.2x real time; compare with SCP_ROS_EXECUTOR=single).
    executor = EventsExecutor() if os.environ.get('SCP_ROS_EXECUTOR', 'events') == 'events' \
        else SingleThreadedExecutor()
    rank = stop_rank or nodes.index
    try:
        for factory in factories:
            node = factory()
            nodes.append(node)
            executor.add_node(node)
            if isinstance(node, ManagedNode):
                node.autostart()
        if len(nodes) > 1:
            share_clocks(nodes, rank)
        # Start-up objects (rclpy, numpy, the schema) never die: keep them out of the collector's
        # full passes, which otherwise stall a callback for milliseconds now and then.
        gc.collect()
        gc.freeze()
        # rclpy's first log call in a process indexes every loaded module for its caller lookup
        # (~20-40 ms with numpy and scipy loaded): pay that here, not at the first warning of a
        # run.
        nodes[0].get_logger().info(f'spinning ({type(executor).__name__}'
                                   + (f', {len(nodes)} nodes)' if len(nodes) > 1 else ')'))
        while not _stop_requested.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParamError as exc:
        print(f'[scp_ros] configuration error: {exc}', file=sys.stderr, flush=True)
        code = 2
    except Exception:  # noqa: BLE001 - report, then make the output safe below
        traceback.print_exc()
        code = 1
    finally:
        stages: dict[int, list[Node]] = {}
        for node in nodes:
            stages.setdefault(rank(node), []).append(node)
        _stop_nodes(executor, [stages[r] for r in sorted(stages)])
        rclpy.try_shutdown()
    return max(code, _exit_code)


def _stop_nodes(executor, stages: list[list[Node]], drain: float = 0.1) -> None:
    """
    Stop the nodes stage by stage: each one's ``safe_stop()``, then ``drain`` s for the rest.

    A stopped node is halted (:meth:`GuardedNode.halt`) and leaves the executor, so it never
    acts on a message after its last safe command; the nodes still in it spin meanwhile (after
    the last stage the process just waits, so the last commands can leave before the nodes
    go).
    """
    remaining = sum(len(stage) for stage in stages)
    for stage in stages:
        for node in stage:
            if isinstance(node, GuardedNode):
                node.halt()
            safe_stop = getattr(node, 'safe_stop', None)
            if safe_stop is not None:
                try:
                    safe_stop()
                except Exception:  # noqa: BLE001 - shutting down: best effort
                    traceback.print_exc()
            executor.remove_node(node)
        remaining -= len(stage)
        if not remaining:
            time.sleep(drain)
            break
        end = time.monotonic() + drain
        try:
            while time.monotonic() < end and rclpy.ok():
                executor.spin_once(timeout_sec=max(end - time.monotonic(), 1e-3))
        except Exception:  # noqa: BLE001 - shutting down: best effort
            traceback.print_exc()
    executor.shutdown(timeout_sec=1.0)
    for stage in stages:
        for node in stage:
            node.destroy_node()

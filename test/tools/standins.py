"""Stand-ins for rclpy in the tools' tests that run without DDS."""


def stand_in_executor(on_spin=None):
    """A class in place of rclpy.executors.SingleThreadedExecutor with the same methods and nothing to run:
    spin_once(timeout_sec) calls ``Exec.on_spin(timeout_sec)`` (None: returns at once). A test may set
    ``on_spin`` on the class later to change what a spin does."""

    class Exec:
        def __init__(self, context=None):
            pass

        def add_node(self, node):
            pass

        def spin_once(self, timeout_sec=None):
            if Exec.on_spin is not None:
                Exec.on_spin(timeout_sec)

        def shutdown(self, timeout_sec=None):
            pass

    Exec.on_spin = on_spin
    return Exec

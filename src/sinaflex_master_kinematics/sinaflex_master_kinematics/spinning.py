"""The spin loop shared by the package's nodes (rclpy; not part of the pure core)."""

import rclpy


def spin_until_shutdown(executor, period_s: float = 0.1):
    """Spin with ``spin_once`` until the context shuts down (Ctrl-C, SIGTERM, shutdown()).

    ``spin_once`` in a loop rather than ``spin()``: the EventsExecutor's ``spin()`` hangs with
    the rclpy 7.1.6 wheels. A callback cut off by Ctrl-C (the context is gone) is a shutdown,
    not a failure; anything raised while the context lives is a real error and propagates.
    """
    while rclpy.ok():
        try:
            executor.spin_once(timeout_sec=period_s)
        except Exception:  # noqa: BLE001
            if rclpy.ok():
                raise
            break

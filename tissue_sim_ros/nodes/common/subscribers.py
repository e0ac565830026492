"""Whether a publisher has subscribers, kept by the middleware's matched events.

A node that publishes an optional second stream (a per-message record, a tool point)
publishes it only while someone subscribes. The publisher's ``matched`` event tells it when
a subscription comes or goes, so no timer polls ``get_subscription_count``.

Why not the poll: both nodes polled their optional publishers' counts at 20 Hz from the
executor. On a 2-core host (rmw_fastrtps), a 1 kHz delay_node link sometimes delivers one
sample, written on time, ~333 ms late at its subscribers; the reliable reader holds every
later sample behind it, the ~330 held ones arrive within a millisecond and a depth-10
subscriber keeps ~1 in 25. With the poll that happened in 16 of 40 runs of a fixed 50 ms
link started after 2.5 s of idle and in 21 of 76 runs of the space preset; with these
events instead, 2 of 10 and 6 of 51. A timer that does nothing in place of the poll: 1 of
10 at 20 Hz (the fixed link; 0 of 10 with no such timer) and, beside these events, 1 of 8
at 200 Hz (the space preset). So the count query made the hold more frequent; the
executor's wake-ups do not seem to. It is rarer now, not gone; its cause inside the
middleware is not known.
"""

from __future__ import annotations

from rclpy.event_handler import PublisherEventCallbacks


__all__ = ['MatchedSubscribers']


class MatchedSubscribers:
    """The number of subscriptions matched to one publisher, from its ``matched`` events.

    Pass :meth:`callbacks` as the publisher's ``event_callbacks``; ``count`` and
    ``subscribed`` are then current from the first spin after a subscription matches or
    leaves. Plain attributes, each replaced whole: read from any thread, at the cost of an
    attribute read in a 1 kHz loop.
    """

    def __init__(self) -> None:
        self.count = 0  # matched subscriptions (the middleware's current_count)
        self.subscribed = False  # count > 0

    def callbacks(self) -> PublisherEventCallbacks:
        """Event callbacks for ``create_publisher(..., event_callbacks=...)``."""
        return PublisherEventCallbacks(matched=self._on_matched)

    def _on_matched(self, status) -> None:
        self.count = int(status.current_count)
        self.subscribed = self.count > 0

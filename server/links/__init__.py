"""server/links: the links between the sites in the live service (issue 13).

* :mod:`server.links.perceived`: which worker sample a therapist was looking at when a drag
  message left their browser (echoed by the client, or estimated from the frames the server
  sent and the measured round trip), checked for plausibility;
* :mod:`server.links.supervisor`: every connection's round trip and loss from heartbeats on
  the sockets the service already has, judged good / degraded / lost against the thresholds
  in :class:`server.settings.Settings`, and ``link_loss`` incidents when the therapist's link
  is lost during a session.

The worker's sample time is the only clock the two sites share: the server compares only its
own clock with itself (heartbeat round trips) and worker sample times with each other.
"""

"""A team in Foxglove: MCAP recordings, a live Foxglove WebSocket bridge, run timelines.

``channels`` turns samples into Foxglove messages (sans-I/O), ``sink`` logs them to the
SDK's channels, ``mcap_file`` records, exports and reads MCAP files, ``bridge`` serves a
live team, ``plot`` draws a run's timeline. README, "Watch in Foxglove", has the topics.
"""

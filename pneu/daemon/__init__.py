"""pneud: the real-time loop process, its ZeroMQ API process and their shared memory (docs/protocol.md)."""

"""Real time: the online generator and UDP streaming.

docs/method.md section 10: one frame per tick with commands taking effect at the next
module (:mod:`.online`), the datagram and command formats (:mod:`.protocol`), the paced
streamer and the reference listener (:mod:`.streaming`).
"""

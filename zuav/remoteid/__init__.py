"""Remote ID (ASTM F3411-22a broadcast): the message codec (:mod:`zuav.remoteid.codec`)."""

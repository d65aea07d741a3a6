# A dependency-free remote controller for `maglev serve` (README.md).  Any C99 compiler:
#   make            builds ./piv_client
#   make run        writes piv-$(RATE).json (`maglev design piv --rate $(RATE) --json`) and runs the
#                   client against the twin on 127.0.0.1:47100 (HOST=… PORT=… RATE=… to change)
# -ffp-contract=off: no fused multiply-add, so the law rounds as Python's does (bit for bit).
CC ?= cc
CFLAGS ?= -O2
CFLAGS += -std=c99 -Wall -Wextra -pedantic -ffp-contract=off
LDLIBS += -lm
HOST ?= 127.0.0.1
PORT ?= 47100
RATE ?= 1000
MAGLEV ?= maglev

piv_client: piv_client.c
	$(CC) $(CFLAGS) -o $@ $< $(LDFLAGS) $(LDLIBS)

piv-$(RATE).json:
	$(MAGLEV) design piv --rate $(RATE) --json > $@.tmp && mv $@.tmp $@

run: piv_client piv-$(RATE).json
	./piv_client $(HOST) $(PORT) piv-$(RATE).json

clean:
	rm -f piv_client piv-*.json

.PHONY: run clean

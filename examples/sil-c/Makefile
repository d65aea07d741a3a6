# A dependency-free remote controller for `maglev serve` (README.md).  Any C99 compiler:
#   make            builds ./piv_client
#   make run        runs it against the twin on 127.0.0.1:47100 (HOST=… PORT=… to change)
# -ffp-contract=off: no fused multiply-add, so the law rounds as Python's does (bit for bit).
CC ?= cc
CFLAGS ?= -O2
CFLAGS += -std=c99 -Wall -Wextra -pedantic -ffp-contract=off
LDLIBS += -lm
HOST ?= 127.0.0.1
PORT ?= 47100

piv_client: piv_client.c
	$(CC) $(CFLAGS) -o $@ $< $(LDFLAGS) $(LDLIBS)

run: piv_client
	./piv_client $(HOST) $(PORT)

clean:
	rm -f piv_client

.PHONY: run clean

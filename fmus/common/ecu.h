/* The ECU variant of a controller (testbench/ecubuild.py): the frames it reads and sends, laid out
 * from the scenario's DBC into "ecu_frames.h" (generated), and its bookkeeping.  A frame's payload
 * is read as one little-endian integer (a Motorola signal's through the big-endian reading), as
 * testbench/can/codec.py (FrameCodec, the Python twin) lays it out. */
#ifndef TESTBENCH_ECU_H
#define TESTBENCH_ECU_H

typedef struct {
    int slot;          /* r[] slot it writes */
    int shift, length, is_signed;
    int mode;          /* 0 the raw integer, 1 raw / divisor (a decimal step), 2 raw * scale */
    double divisor, scale, offset;
    int ranged;        /* a value outside [minimum, maximum] rejects the frame */
    double minimum, maximum;
    int big_endian;
} EcuRxSignal;

typedef struct {
    int slot;          /* r[] slot it reads; -1: raw 0 clamped into range */
    int shift, length, is_signed;
    double scale, offset;
    long long raw_min, raw_max;
    int big_endian;
} EcuTxSignal;

typedef struct {
    int rx_data, rx_clock, tx_data, tx_clock;  /* a terminal's value references */
} EcuTerminal;

typedef struct {
    unsigned int id;
    int extended, dlc, fd;
    int counter_shift, counter_length, counter_big_endian;  /* counter_length 0: no end-to-end protection */
    int checksum_byte;
    unsigned char crc_seed;    /* the CRC-8 register after the ID's two bytes (testbench/can/e2e.py) */
    double cycle_s;            /* a sent frame's cycle time */
    int terminal;              /* ECU_TERMINALS' index: the bus it is on */
    int n;
    const EcuRxSignal *rx;     /* a received frame's signals */
    const EcuTxSignal *tx;     /* a sent frame's signals */
    int wire;                  /* bytes on the wire: dlc, and a secured frame's SecOC trailer and padding */
    int secured;               /* SecOC (testbench/can/secoc.py): a freshness value and a MAC after the payload */
} EcuFrame;

#include "ecu_frames.h"  /* generated: ECU_N_TERMINALS, ECU_TERMINALS[], ECU_N_RX, ECU_RX[], ECU_N_TX, ECU_TX[],
                           ECU_SECOC (and its ECU_SECOC_*_BITS) */
#if ECU_SECOC
#include "hmac_sha256.h"  /* the accelerator's SHA-256 too (testbench/_speedups/can.c) */
#endif

typedef struct {
    double next_tx;                       /* s: when the sent frames are next due */
    unsigned int counter[ECU_N_TX + 1];   /* each sent frame's rolling counter */
    int last_counter[ECU_N_RX + 1];       /* each received frame's last counter (-1: none yet) */
#if ECU_SECOC
    unsigned long long fv[ECU_N_TX + 1];  /* SecOC: each sent frame's message counter */
    long long fv_last[ECU_N_RX + 1];      /* SecOC: each received frame's last accepted one (-1: none) */
    unsigned int trip;                    /* the run's trip counter (parameter secoc_trip) */
    TbHmacKey key;                        /* parameter secoc_key's HMAC states */
#endif
} EcuState;

#endif

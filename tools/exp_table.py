#!/usr/bin/env python3
"""Print the table of `crates/core/src/exp.rs`: for j = 0 … 127, the f64 nearest 2^(j/128)
and the relative tail (2^(j/128) − T_j) / T_j rounded to f64, as bit patterns.

Computed with Python's `decimal` at 60 significant digits (its `exp` and `ln` are correctly
rounded at the context precision), so both columns are the correctly rounded f64 values.
Usage: python3 tools/exp_table.py > /tmp/table.rs, then paste the array into exp.rs.
"""
import struct
from decimal import Decimal, getcontext

getcontext().prec = 60
LN2 = Decimal(2).ln()


def bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


print("const TABLE_BITS: [(u64, u64); N] = [")
for j in range(128):
    exact = (Decimal(j) / 128 * LN2).exp()
    t = float(exact)
    tail = float((exact - Decimal(t)) / Decimal(t))
    print(f"    (0x{bits(t):016x}, 0x{bits(tail):016x}),")
print("];")

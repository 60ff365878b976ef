"""What NI documents about the products the backends meet, by ``Device.product_type``.

One table, read by the backends (capability checks, the delta-sigma input delay, the
IEPE settling wait), by ``hardware check`` and by the fake (which behaves as the table
says).  Sources, each to be verified against the sheet of the module in hand:

* **X Series** (PCIe/PXIe-63xx; *X Series User Manual*, "Watchdog Timer"): the watchdog
  sets **DIO and PFI lines** to expiration states, **not AO**; hardware-timed single
  point on AI and AO; the sample clock divides a 100 MHz timebase (5000 S/s exact).
* **cDAQ-9178 chassis** (*cDAQ-917x User Manual*, "Watchdog Timer"): analogue, digital
  and counter outputs of its modules go to expiration states; after an expiry "the
  chassis cannot perform any operation until the cDAQ chassis is reset"
  (``Device.reset_device``), and no other task may run while the watchdog task starts.
  C Series modules offer no hardware-timed single point.
* **NI 9234** (*NI 9234 Specifications*): delta-sigma ADC, data rates
  ``fs = (13.1072 MHz / 256) / n``, n = 1..31 (51.2 kS/s down to 1.652 kS/s; NI-DAQmx
  coerces a request to the next rate at or above it: 5000 S/s -> 5120 S/s); input delay
  ``38.4 / fs + 3 us`` (7.50 ms at 5120 S/s); with IEPE excitation the input is AC
  coupled, -3 dB at 0.5 Hz.
* **NI 9205** (SAR, multiplexed), **NI 9263** (AO), **NI 9472** (DO), **NI 9421** (DI):
  no input delay beyond the multiplexer's microseconds (not modelled).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Product:
    """What the backends need to know of one product type."""

    family: str  #: "X Series", "cDAQ chassis", "C Series"
    hwtsp: bool = False  #: hardware-timed single point (AI and AO)
    watchdog: bool = False  #: has a watchdog timer (the device named in the map)
    watchdog_ao: bool = False  #: its watchdog can set AO expiration states
    locks_on_expiry: bool = False  #: after an expiry only a device reset recovers
    delta_sigma_fm_hz: float = 0.0  #: master timebase of a delta-sigma ADC (0: none)
    delay_samples: float = 0.0  #: input delay = delay_samples / fs + delay_extra_s
    delay_extra_s: float = 0.0
    iepe_ac_cutoff_hz: float = 0.0  #: IEPE input's AC-coupling -3 dB frequency


PRODUCTS: dict[str, Product] = {
    "PCIe-6363": Product("X Series", hwtsp=True, watchdog=True, watchdog_ao=False),
    "PXIe-6363": Product("X Series", hwtsp=True, watchdog=True, watchdog_ao=False),
    "cDAQ-9178": Product("cDAQ chassis", watchdog=True, watchdog_ao=True,
                         locks_on_expiry=True),
    "cDAQ-9174": Product("cDAQ chassis", watchdog=True, watchdog_ao=True,
                         locks_on_expiry=True),
    "NI 9205": Product("C Series"),
    "NI 9263": Product("C Series"),
    "NI 9472": Product("C Series"),
    "NI 9421": Product("C Series"),
    "NI 9234": Product("C Series", delta_sigma_fm_hz=13.1072e6, delay_samples=38.4,
                       delay_extra_s=3e-6, iepe_ac_cutoff_hz=0.5),
}
#: IEPE inputs are waited for this many AC-coupling time constants after the excitation
#: comes on (e^-15 = 3e-7 of the bias step left: 3 uV of a 10 V bias)
IEPE_SETTLE_TAU = 15.0


def product(product_type: str) -> Product | None:
    """The table's entry, ``None`` for a product it does not know."""
    return PRODUCTS.get(product_type)


def coerced_rate(product_type: str, rate_hz: float) -> float:
    """The rate NI-DAQmx commits for a request of ``rate_hz`` [S/s]: a delta-sigma
    module's next rate at or above the request (``fm / 256 / n``), else the request."""
    p = PRODUCTS.get(product_type)
    if p is None or not p.delta_sigma_fm_hz:
        return float(rate_hz)
    top = p.delta_sigma_fm_hz / 256.0
    n = max(1, min(31, math.floor(top / rate_hz + 1e-9)))
    return top / n


def input_delay_s(product_type: str, rate_hz: float) -> float:
    """The module's documented input delay at the committed ``rate_hz`` [s]."""
    p = PRODUCTS.get(product_type)
    if p is None or not p.delay_samples:
        return 0.0
    return p.delay_samples / rate_hz + p.delay_extra_s


def iepe_settle_s(product_type: str) -> float:
    """How long an IEPE input of this module needs after its excitation comes on [s]."""
    p = PRODUCTS.get(product_type)
    if p is None or not p.iepe_ac_cutoff_hz:
        return 0.0
    return IEPE_SETTLE_TAU / (2.0 * math.pi * p.iepe_ac_cutoff_hz)

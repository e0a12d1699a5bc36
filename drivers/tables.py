"""Register tables: one frozen table per servo model (data, not code).

Each :class:`ServoModel` lists its control-table registers with the names of
the vendor manuals (``Goal_Position``, ``Present_Position`` ...): address,
size [bytes], sign encoding, memory area (EEPROM or RAM) and access. The bus
implementations and the emulator both read these tables, so a vendor
difference is a row here, never a branch in code.

Sources of the figures (facts, not prose): the ROBOTIS e-manual control tables
of the XL330-M288-T, XL430-W250-T, XM430-W350-T, and of ToddlerBot's XC330-T288-T,
XC430-W150-T, 2XC430-W250-T, 2XL430-W250-T and XM430-W210-T (Protocol 2.0, X series),
and the Feetech SMS/STS memory table of the STS3215 (as used by Feetech's
``sms_sts`` SDK class and by LeRobot). Dynamixel multi-byte values are
little-endian two's complement where signed; Feetech STS values are
little-endian sign-magnitude with the sign bit given per register
(bit 15 for positions and speeds, bit 11 for ``Homing_Offset``, bit 10 for
``Present_Load``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType
from typing import Literal

from robot_ik.errors import InputError, UnknownNameError


class Area(Enum):
    """Memory area of a register: EEPROM registers are locked while torque is on."""

    EEPROM = "EEPROM"
    RAM = "RAM"


Encoding = Literal["unsigned", "twos", "sign_magnitude"]


@dataclass(frozen=True)
class Register:
    """One control-table register.

    Attributes:
        name: the vendor manual's name, e.g. ``"Goal_Position"``.
        address: first byte address in the control table.
        size: width [bytes], 1, 2 or 4.
        area: EEPROM or RAM.
        access: ``"R"`` (read only) or ``"RW"``.
        encoding: ``"unsigned"``, ``"twos"`` (two's complement) or
            ``"sign_magnitude"`` (Feetech) with the sign at ``sign_bit``.
        sign_bit: bit index of the sign for ``"sign_magnitude"``.
        default: value after power-up / factory reset.
    """

    name: str
    address: int
    size: int
    area: Area
    access: Literal["R", "RW"]
    encoding: Encoding = "unsigned"
    sign_bit: int = 0
    default: int = 0
    _range: tuple[int, int] = field(init=False, repr=False, compare=False, default=(0, 0))

    def __post_init__(self) -> None:
        bits = 8 * self.size
        if self.encoding == "unsigned":
            lo, hi = 0, (1 << bits) - 1
        elif self.encoding == "twos":
            lo, hi = -(1 << (bits - 1)), (1 << (bits - 1)) - 1
        else:
            hi = (1 << self.sign_bit) - 1
            lo = -hi
        # Derived once: registers are read and written at every tick of a control loop.
        object.__setattr__(self, "_range", (lo, hi))

    @property
    def value_range(self) -> tuple[int, int]:
        """Smallest and largest encodable value."""
        return self._range

    def encode(self, value: int) -> bytes:
        """Little-endian bytes of ``value``.

        Raises:
            InputError: value not an int or outside :attr:`value_range`.
        """
        lo, hi = self._range
        if type(value) is not int or not lo <= value <= hi:  # bool is not an int here
            raise InputError(f"value {value!r} for register {self.name} outside {lo}..{hi}")
        if value < 0:
            if self.encoding == "twos":
                value &= (1 << (8 * self.size)) - 1
            else:  # sign_magnitude (unsigned registers have no negative values)
                value = -value | (1 << self.sign_bit)
        return value.to_bytes(self.size, "little")

    @property
    def wire_code(self) -> str:
        """The :mod:`struct` code of the register's little-endian bytes: signed for
        two's complement, else unsigned (sign-magnitude is fixed up by
        :meth:`from_wire`)."""
        code = {1: "B", 2: "H", 4: "I"}[self.size]
        return code.lower() if self.encoding == "twos" else code

    def to_wire(self, values: list[int]) -> list[int]:
        """``values`` as :attr:`wire_code` packs them: the whole list checked at once.

        Raises:
            InputError: a value not an int or outside :attr:`value_range` (named as
                :meth:`encode` names it).
        """
        lo, hi = self._range
        if min(values) < lo or max(values) > hi or not set(map(type, values)) <= {int}:
            for v in values:
                self.encode(v)  # raises for the first bad value
        if self.encoding != "sign_magnitude" or min(values) >= 0:
            return values
        sign = 1 << self.sign_bit
        return [v if v >= 0 else -v | sign for v in values]

    def from_wire(self, raw: list[int] | tuple[int, ...]) -> list[int]:
        """Values of a list unpacked with :attr:`wire_code` (the inverse of :meth:`to_wire`)."""
        if self.encoding != "sign_magnitude":
            return list(raw)
        sign = 1 << self.sign_bit
        return [-(v & (sign - 1)) if v & sign else v for v in raw]

    def decode(self, data: bytes | bytearray | list[int]) -> int:
        """Value of the little-endian bytes ``data`` (exactly :attr:`size` of them)."""
        if len(data) != self.size:
            raise InputError(f"register {self.name} needs {self.size} bytes, got {len(data)}")
        raw = int.from_bytes(data, "little")
        if self.encoding == "unsigned":
            return raw
        if self.encoding == "twos":
            return raw - (1 << (8 * self.size)) if raw >= 1 << (8 * self.size - 1) else raw
        if raw & (1 << self.sign_bit):
            return -(raw & ((1 << self.sign_bit) - 1))
        return raw


@dataclass(frozen=True)
class ServoModel:
    """A servo model: identity, protocol and control table.

    Attributes:
        name: e.g. ``"XL430-W250"``.
        protocol: ``"dynamixel"`` (Protocol 2.0) or ``"feetech"`` (SCS/STS).
        model_number: value of ``Model_Number`` and of the ping reply.
        ticks_per_rev: position resolution [ticks / turn].
        registers: name -> :class:`Register`.
        firmware_version: firmware the emulator reports.
        fast_sync_read: the firmware answers Fast Sync Read (0x8A).
        max_speed: no-load speed [ticks/s] of the emulator's motion model.
        hardware_error_register: register holding the hardware error bits.
        return_delay_unit: seconds per count of ``Return_Delay_Time``.
    """

    name: str
    protocol: Literal["dynamixel", "feetech"]
    model_number: int
    ticks_per_rev: int
    registers: MappingProxyType[str, Register] = field(repr=False)
    firmware_version: int = 0
    fast_sync_read: bool = False
    max_speed: float = 4096.0
    hardware_error_register: str = "Hardware_Error_Status"
    return_delay_unit: float = 2e-6

    def register(self, name: str) -> Register:
        """The register called ``name``.

        Raises:
            UnknownNameError: listing this model's registers.
        """
        try:
            return self.registers[name]
        except KeyError:
            raise UnknownNameError(f"{self.name} register", name, self.registers) from None

    def table_size(self) -> int:
        """Bytes of the control table (one past the highest register)."""
        return max(r.address + r.size for r in self.registers.values())


def _table(*rows: tuple) -> MappingProxyType[str, Register]:
    regs = {}
    for row in rows:
        name, addr, size, area, access, *rest = row
        enc: Encoding = rest[0] if rest else "unsigned"
        sign_bit = rest[1] if len(rest) > 1 else 0
        default = rest[2] if len(rest) > 2 else 0
        regs[name] = Register(name, addr, size, area, access, enc, sign_bit, default)
    return MappingProxyType(regs)


E, R = Area.EEPROM, Area.RAM
#: What ``Present_Temperature`` shows on an idle servo [deg C].
ROOM_TEMPERATURE = 25
#: Nominal supply [0.1 V] by Dynamixel model number: the recommended input voltage of the
#: ROBOTIS e-manual's specification of each model (https://emanual.robotis.com/docs/en/dxl/x/
#: xl330-m288/, .../xl430-w250/, .../xm430-w350/, .../xc330-t288/, .../xc430-w150/,
#: .../xm430-w210/, .../2xc430-w250/, .../2xl430-w250/).
NOMINAL_SUPPLY = {
    1200: 50,  # XL330-M288: 5.0 V
    1060: 120,  # XL430-W250: 12.0 V
    1020: 120,  # XM430-W350: 12.0 V
    1220: 111,  # XC330-T288: 11.1 V
    1070: 120,  # XC430-W150: 12.0 V
    1030: 120,  # XM430-W210: 12.0 V
    1160: 120,  # 2XC430-W250: 12.0 V
    1090: 111,  # 2XL430-W250: 11.1 V
}


def _x_series(
    *,
    model_number: int,
    current: bool,
    temp_limit: int,
    vmax: int,
    vmin: int,
    current_limit: int,
    velocity_limit: int,
    voltage: int | None = None,
) -> MappingProxyType[str, Register]:
    """X-series Protocol 2.0 control table; the models differ in a few rows and defaults.

    ``voltage`` is the nominal supply [0.1 V] that ``Present_Input_Voltage`` shows
    (default: :data:`NOMINAL_SUPPLY` of the model, else the middle of the voltage limits).
    """
    supply = NOMINAL_SUPPLY.get(model_number, (vmin + vmax) // 2) if voltage is None else voltage
    rows: list[tuple] = [
        ("Model_Number", 0, 2, E, "R", "unsigned", 0, model_number),
        ("Model_Information", 2, 4, E, "R"),
        ("Firmware_Version", 6, 1, E, "R", "unsigned", 0, 52),
        ("ID", 7, 1, E, "RW", "unsigned", 0, 1),
        ("Baud_Rate", 8, 1, E, "RW", "unsigned", 0, 1),
        ("Return_Delay_Time", 9, 1, E, "RW", "unsigned", 0, 250),
        ("Drive_Mode", 10, 1, E, "RW"),
        ("Operating_Mode", 11, 1, E, "RW", "unsigned", 0, 3),
        ("Secondary_ID", 12, 1, E, "RW", "unsigned", 0, 255),
        ("Protocol_Type", 13, 1, E, "RW", "unsigned", 0, 2),
        ("Homing_Offset", 20, 4, E, "RW", "twos"),
        ("Moving_Threshold", 24, 4, E, "RW", "unsigned", 0, 10),
        ("Temperature_Limit", 31, 1, E, "RW", "unsigned", 0, temp_limit),
        ("Max_Voltage_Limit", 32, 2, E, "RW", "unsigned", 0, vmax),
        ("Min_Voltage_Limit", 34, 2, E, "RW", "unsigned", 0, vmin),
        ("PWM_Limit", 36, 2, E, "RW", "unsigned", 0, 885),
        ("Velocity_Limit", 44, 4, E, "RW", "unsigned", 0, velocity_limit),
        ("Max_Position_Limit", 48, 4, E, "RW", "unsigned", 0, 4095),
        ("Min_Position_Limit", 52, 4, E, "RW", "unsigned", 0, 0),
        ("Shutdown", 63, 1, E, "RW", "unsigned", 0, 52),
        ("Torque_Enable", 64, 1, R, "RW"),
        ("LED", 65, 1, R, "RW"),
        ("Status_Return_Level", 68, 1, R, "RW", "unsigned", 0, 2),
        ("Registered_Instruction", 69, 1, R, "R"),
        ("Hardware_Error_Status", 70, 1, R, "R"),
        ("Velocity_I_Gain", 76, 2, R, "RW", "unsigned", 0, 1000),
        ("Velocity_P_Gain", 78, 2, R, "RW", "unsigned", 0, 100),
        ("Position_D_Gain", 80, 2, R, "RW"),
        ("Position_I_Gain", 82, 2, R, "RW"),
        ("Position_P_Gain", 84, 2, R, "RW", "unsigned", 0, 800),
        ("Feedforward_2nd_Gain", 88, 2, R, "RW"),
        ("Feedforward_1st_Gain", 90, 2, R, "RW"),
        ("Bus_Watchdog", 98, 1, R, "RW"),
        ("Goal_PWM", 100, 2, R, "RW", "twos"),
        ("Goal_Velocity", 104, 4, R, "RW", "twos"),
        ("Profile_Acceleration", 108, 4, R, "RW"),
        ("Profile_Velocity", 112, 4, R, "RW"),
        ("Goal_Position", 116, 4, R, "RW", "twos"),
        ("Realtime_Tick", 120, 2, R, "R"),
        ("Moving", 122, 1, R, "R"),
        ("Moving_Status", 123, 1, R, "R"),
        ("Present_PWM", 124, 2, R, "R", "twos"),
        ("Present_Velocity", 128, 4, R, "R", "twos"),
        ("Present_Position", 132, 4, R, "R", "twos"),
        ("Velocity_Trajectory", 136, 4, R, "R", "twos"),
        ("Position_Trajectory", 140, 4, R, "R", "twos"),
        ("Present_Input_Voltage", 144, 2, R, "R", "unsigned", 0, supply),
        ("Present_Temperature", 146, 1, R, "R", "unsigned", 0, ROOM_TEMPERATURE),
    ]
    if current:
        rows += [
            ("Current_Limit", 38, 2, E, "RW", "unsigned", 0, current_limit),
            ("Goal_Current", 102, 2, R, "RW", "twos"),
            ("Present_Current", 126, 2, R, "R", "twos"),
        ]
    else:  # XL430, XC430, 2XL430, 2XC430: no current sensing, Present_Load at the same address
        rows += [("Present_Load", 126, 2, R, "R", "twos")]
    return _table(*sorted(rows, key=lambda r: r[1]))


# Dynamixel hardware-error bits (Hardware_Error_Status, address 70).
DXL_HW_INPUT_VOLTAGE = 0x01
DXL_HW_OVERHEATING = 0x04
DXL_HW_ENCODER = 0x08
DXL_HW_ELECTRICAL_SHOCK = 0x10
DXL_HW_OVERLOAD = 0x20
# Protocol 2.0 status "error" byte: bit 7 alert, bits 0..6 an error number.
DXL_STATUS_ALERT = 0x80
DXL_ERR_RESULT_FAIL = 1
DXL_ERR_INSTRUCTION = 2
DXL_ERR_CRC = 3
DXL_ERR_DATA_RANGE = 4
DXL_ERR_DATA_LENGTH = 5
DXL_ERR_DATA_LIMIT = 6
DXL_ERR_ACCESS = 7

# Feetech status error bits (the status packet's error byte and register Status, 65).
STS_ERR_VOLTAGE = 0x01
STS_ERR_ANGLE = 0x02
STS_ERR_OVERHEAT = 0x04
STS_ERR_OVERCURRENT = 0x08
STS_ERR_OVERLOAD = 0x20

#: Hardware-error bits by kind, per protocol (used by fault injection and messages).
HARDWARE_ERROR_BITS: dict[str, dict[str, int]] = {
    "dynamixel": {
        "voltage": DXL_HW_INPUT_VOLTAGE,
        "overheat": DXL_HW_OVERHEATING,
        "encoder": DXL_HW_ENCODER,
        "shock": DXL_HW_ELECTRICAL_SHOCK,
        "overload": DXL_HW_OVERLOAD,
    },
    "feetech": {
        "voltage": STS_ERR_VOLTAGE,
        "angle": STS_ERR_ANGLE,
        "overheat": STS_ERR_OVERHEAT,
        "overcurrent": STS_ERR_OVERCURRENT,
        "overload": STS_ERR_OVERLOAD,
    },
}


#: Bus speed [bit/s] of each ``Baud_Rate`` register value, per protocol: the ROBOTIS
#: e-manual's X-series table, and Feetech's STS memory table (values 5..7 are 76,800,
#: 57,600 and 38,400 there; LeRobot's and rustypot's tables say 57,600, 38,400, 19,200).
BAUD_RATES: dict[str, dict[int, int]] = {
    "dynamixel": {0: 9600, 1: 57_600, 2: 115_200, 3: 1_000_000, 4: 2_000_000,
                  5: 3_000_000, 6: 4_000_000},
    "feetech": {0: 1_000_000, 1: 500_000, 2: 250_000, 3: 128_000, 4: 115_200,
                5: 76_800, 6: 57_600, 7: 38_400},
}  # fmt: skip


def baud_register_value(protocol: str, baudrate: int) -> int:
    """The ``Baud_Rate`` register value for ``baudrate`` [bit/s].

    Raises:
        InputError: a rate the servos of ``protocol`` cannot take, naming those they can.
    """
    for value, rate in BAUD_RATES[protocol].items():
        if rate == baudrate:
            return value
    rates = ", ".join(str(r) for r in sorted(BAUD_RATES[protocol].values()))
    raise InputError(f"{protocol} servos cannot run at {baudrate} baud; rates: {rates}")


def describe_error_bits(protocol: str, bits: int) -> str:
    """Human-readable names of hardware-error ``bits``, e.g. ``"overload|overheat"``."""
    names = [k for k, b in HARDWARE_ERROR_BITS[protocol].items() if bits & b]
    rest = bits & ~sum(HARDWARE_ERROR_BITS[protocol].values())
    if rest:
        names.append(f"0x{rest:02x}")
    return "|".join(names) or "none"


def _x_model(
    name: str,
    model_number: int,
    *,
    rpm: float,
    current: bool,
    temp_limit: int,
    vmax: int,
    vmin: int,
    current_limit: int,
    velocity_limit: int,
) -> ServoModel:
    """An X-series Dynamixel (4096 ticks a turn, firmware 52, Fast Sync Read) whose control
    table is :func:`_x_series` with these rows; ``rpm`` is the no-load speed [rev/min]."""
    table = _x_series(
        model_number=model_number,
        current=current,
        temp_limit=temp_limit,
        vmax=vmax,
        vmin=vmin,
        current_limit=current_limit,
        velocity_limit=velocity_limit,
    )
    return ServoModel(
        name,
        "dynamixel",
        model_number,
        4096,
        table,
        firmware_version=52,
        fast_sync_read=True,
        max_speed=rpm / 60 * 4096,
    )


XL330_M288 = _x_model(
    "XL330-M288", 1200, rpm=103, current=True, temp_limit=70, vmax=70,
    vmin=35, current_limit=1750, velocity_limit=445,
)  # fmt: skip
XL430_W250 = _x_model(
    "XL430-W250", 1060, rpm=57, current=False, temp_limit=72, vmax=140,
    vmin=60, current_limit=0, velocity_limit=265,
)  # fmt: skip
XM430_W350 = _x_model(
    "XM430-W350", 1020, rpm=46, current=True, temp_limit=80, vmax=160,
    vmin=95, current_limit=1193, velocity_limit=200,
)  # fmt: skip

# ToddlerBot's servos (models/toddlerbot). Figures from the ROBOTIS e-manual control tables of
# the XC330-T288-T, XC430-W150-T, 2XC430-W250-T, 2XL430-W250-T and XM430-W210-T; max_speed is the
# no-load speed at the recommended voltage. A 2XC430 / 2XL430 is one housing with two axes: each
# axis answers on its own ID with its own X-series control table (the two share the baud rate),
# so each axis is one servo here (DUAL_: the two-axis housings).
XC330_T288 = _x_model(
    "XC330-T288", 1220, rpm=65, current=True, temp_limit=70, vmax=140,
    vmin=55, current_limit=910, velocity_limit=320,
)  # fmt: skip
XC430_W150 = _x_model(
    "XC430-W150", 1070, rpm=106, current=False, temp_limit=80, vmax=160,
    vmin=60, current_limit=0, velocity_limit=460,
)  # fmt: skip
DUAL_XC430_W250 = _x_model(
    "2XC430-W250", 1160, rpm=64, current=False, temp_limit=80, vmax=160,
    vmin=60, current_limit=0, velocity_limit=275,
)  # fmt: skip
DUAL_XL430_W250 = _x_model(
    "2XL430-W250", 1090, rpm=57, current=False, temp_limit=72, vmax=140,
    vmin=60, current_limit=0, velocity_limit=250,
)  # fmt: skip
XM430_W210 = _x_model(
    "XM430-W210", 1030, rpm=77, current=True, temp_limit=80, vmax=160,
    vmin=95, current_limit=1193, velocity_limit=330,
)  # fmt: skip

STS3215 = ServoModel(
    "STS3215", "feetech", 777, 4096,
    _table(
        ("Firmware_Major_Version", 0, 1, E, "R", "unsigned", 0, 3),
        ("Firmware_Minor_Version", 1, 1, E, "R", "unsigned", 0, 10),
        ("Model_Number", 3, 2, E, "R", "unsigned", 0, 777),
        ("ID", 5, 1, E, "RW", "unsigned", 0, 1),
        ("Baud_Rate", 6, 1, E, "RW"),
        ("Return_Delay_Time", 7, 1, E, "RW", "unsigned", 0, 250),
        ("Response_Status_Level", 8, 1, E, "RW", "unsigned", 0, 1),
        ("Min_Position_Limit", 9, 2, E, "RW", "unsigned", 0, 0),
        ("Max_Position_Limit", 11, 2, E, "RW", "unsigned", 0, 4095),
        ("Max_Temperature_Limit", 13, 1, E, "RW", "unsigned", 0, 70),
        ("Max_Voltage_Limit", 14, 1, E, "RW", "unsigned", 0, 140),
        ("Min_Voltage_Limit", 15, 1, E, "RW", "unsigned", 0, 40),
        ("Max_Torque_Limit", 16, 2, E, "RW", "unsigned", 0, 1000),
        ("Phase", 18, 1, E, "RW", "unsigned", 0, 12),
        ("Unloading_Condition", 19, 1, E, "RW", "unsigned", 0, 44),
        ("LED_Alarm_Condition", 20, 1, E, "RW", "unsigned", 0, 47),
        ("P_Coefficient", 21, 1, E, "RW", "unsigned", 0, 32),
        ("D_Coefficient", 22, 1, E, "RW", "unsigned", 0, 32),
        ("I_Coefficient", 23, 1, E, "RW"),
        ("Minimum_Startup_Force", 24, 2, E, "RW", "unsigned", 0, 16),
        ("CW_Dead_Zone", 26, 1, E, "RW", "unsigned", 0, 1),
        ("CCW_Dead_Zone", 27, 1, E, "RW", "unsigned", 0, 1),
        ("Protection_Current", 28, 2, E, "RW", "unsigned", 0, 500),
        ("Angular_Resolution", 30, 1, E, "RW", "unsigned", 0, 1),
        ("Homing_Offset", 31, 2, E, "RW", "sign_magnitude", 11),
        ("Operating_Mode", 33, 1, E, "RW"),
        ("Protective_Torque", 34, 1, E, "RW", "unsigned", 0, 20),
        ("Protection_Time", 35, 1, E, "RW", "unsigned", 0, 200),
        ("Overload_Torque", 36, 1, E, "RW", "unsigned", 0, 80),
        ("Velocity_closed_loop_P_proportional_coefficient", 37, 1, E, "RW", "unsigned", 0, 10),
        ("Over_Current_Protection_Time", 38, 1, E, "RW", "unsigned", 0, 200),
        ("Velocity_closed_loop_I_integral_coefficient", 39, 1, E, "RW", "unsigned", 0, 200),
        ("Torque_Enable", 40, 1, R, "RW"),
        ("Acceleration", 41, 1, R, "RW"),
        ("Goal_Position", 42, 2, R, "RW", "sign_magnitude", 15),
        ("Goal_Time", 44, 2, R, "RW"),
        ("Goal_Velocity", 46, 2, R, "RW", "sign_magnitude", 15),
        ("Torque_Limit", 48, 2, R, "RW", "unsigned", 0, 1000),
        ("Lock", 55, 1, R, "RW"),
        ("Present_Position", 56, 2, R, "R", "sign_magnitude", 15),
        ("Present_Velocity", 58, 2, R, "R", "sign_magnitude", 15),
        ("Present_Load", 60, 2, R, "R", "sign_magnitude", 10),
        ("Present_Voltage", 62, 1, R, "R", "unsigned", 0, 120),
        ("Present_Temperature", 63, 1, R, "R", "unsigned", 0, 30),
        ("Status", 65, 1, R, "R"),
        ("Moving", 66, 1, R, "R"),
        ("Present_Current", 69, 2, R, "R"),
        # Factory parameters (the maker's table documents no power-on values: 0 here)
        ("Moving_Velocity_Threshold", 80, 1, E, "RW"),
        ("DTs", 81, 1, E, "RW"),
        ("Velocity_Unit_Factor", 82, 1, E, "RW"),
        ("Hts", 83, 1, E, "RW"),
        ("Maximum_Velocity_Limit", 84, 1, E, "RW"),
        ("Maximum_Acceleration", 85, 1, E, "RW"),
        ("Acceleration_Multiplier", 86, 1, E, "RW"),
    ),
    firmware_version=3,
    fast_sync_read=False,
    max_speed=3400.0,  # ~0.222 s / 60 deg at 7.4 V (datasheet), ~50 rpm
    hardware_error_register="Status",
    return_delay_unit=2e-6,
)  # fmt: skip

#: Every known model, by name.
MODELS: MappingProxyType[str, ServoModel] = MappingProxyType(
    {
        m.name: m
        for m in (
            XL330_M288,
            XL430_W250,
            XM430_W350,
            XC330_T288,
            XC430_W150,
            DUAL_XC430_W250,
            DUAL_XL430_W250,
            XM430_W210,
            STS3215,
        )
    }
)


def model_by_name(name: str) -> ServoModel:
    """The model called ``name`` (e.g. ``"STS3215"``).

    Raises:
        UnknownNameError: listing the known models.
    """
    try:
        return MODELS[name]
    except KeyError:
        raise UnknownNameError("servo model", name, MODELS) from None


def model_by_number(protocol: str, number: int) -> ServoModel:
    """The model of ``protocol`` whose model number is ``number``.

    Raises:
        UnknownNameError: listing the known model numbers of that protocol.
    """
    for m in MODELS.values():
        if m.protocol == protocol and m.model_number == number:
            return m
    known = [f"{m.model_number} ({m.name})" for m in MODELS.values() if m.protocol == protocol]
    raise UnknownNameError(f"{protocol} model number", str(number), known)

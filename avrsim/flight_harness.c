/*
 * flight_harness: the FLIGHT firmware (flight.elf) in simavr with its peripherals modelled at the
 * pins, driven in lockstep by the host over stdin/stdout (host/target_avr_flight.py).
 *
 *   flight_harness [--events FILE] [--stack-from ADDR] flight.elf
 *
 * Peripherals (ATmega2560 pins of firmware/arduino/src/board_pins.h):
 *   HC-SR04 x10   trigger D22+i (PA0..PA7, PC7, PC6, PC5), echo PK0..PK7 / PB4..PB6. A trigger
 *                 pulse of at least 10 us: after the 8-cycle 40 kHz burst (200 us) the echo pin is
 *                 high for 58 us per cm; nothing in range: high for 38 ms; dead: no pulse.
 *   MB1240        RX on its trigger pin (held high >= 20 us starts a reading), PW output on its
 *                 echo pin: 147 us per inch; nothing in range: the sensor's maximum range.
 *   MPU-9250      TWI slave 0x68: WHO_AM_I 0x71, PWR_MGMT_1, CONFIG, GYRO_CONFIG / ACCEL_CONFIG
 *                 full scale (counts rescaled from the host's), INT_PIN_CFG bypass, data registers
 *                 0x3B..0x48 big-endian.
 *   AK8963        TWI slave 0x0C behind the bypass: WIA 0x48, ST1 DRDY at 100 Hz in continuous
 *                 mode 2, HXL..HZH little-endian (counts / the ASA adjustment), ST2 (HOFL, BITM),
 *                 CNTL1, ASAX..ASAZ readable in fuse ROM access mode.
 *   NEO-6M        GGA + RMC every 200 ms (5 Hz) on RXD1 at 9600 baud, one byte per 10 bit times.
 *   PPM           PE4 (INT4): positive separator pulses, rising edge to rising edge = channel.
 *   Servo capture PE3, PH3, PH4, PH5: the width of each pulse from its edges' cycle stamps.
 *   UART0         bytes to and from the host (the firmware's PING/REQUEST link).
 *   UART2         the TELEM bytes, returned to the host.
 *
 * Lockstep protocol (little-endian; every host message starts with one type byte):
 *   'C' config    see read_config (sonar kinds, IMU sensitivities, ASA, PPM frame)
 *   'S' truth     see read_truth (ranges, IMU counts, GPS fix, sticks, fault switches)
 *   'U' n:u16 b[n] bytes for UART0
 *   'R' us:u32    run that long in simulated time, then answer with a report (send_report)
 *   'Q'           quit
 * Nothing else reaches the firmware: what it knows comes through its pins.
 *
 * Probe: the firmware writes addresses (GPIOR2:GPIOR1) with marks 200..204 at start, and marks 210
 * / 211 around each step; at 211 the harness reads the step's mode, flags, servo targets and
 * sensor ranges from SRAM for the report and the event log (a debugger's view, for measurements;
 * the firmware's inputs never come that way).
 *
 * Event log (--events): one line per event, cycle stamps:
 *   ECHO i trig_rise trig_fall rise fall cm       (cycles; cm the pulse encodes, -1 no echo)
 *   SERVO k rise_cycle fall_cycle width_us_x100
 *   STEP begin_cycle end_cycle mode flags out0 out1 out2 out3
 *   RANGE i measured_cm model_cm                   (each fresh reading at a step)
 *   TWI cycle addr W|R reg byte                     (each byte written to or read from a chip)
 *   PPM cycle frame_us rise_us...                   (each frame's rising edges from its start)
 *   NMEA cycle utc_ms fix lat lon sats speed course hex   (each epoch's sentences)
 *   U1 hex                                          (the bytes put on RXD1 since the previous epoch)
 */
#define _GNU_SOURCE
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <sim_irq.h>
#include <sim_cycle_timers.h>
#include <avr_ioport.h>
#include <avr_twi.h>
#include <avr_uart.h>

#define F_CPU 16000000ULL
#define CYC_PER_US 16
#define US(x) ((avr_cycle_count_t)(x) * CYC_PER_US)
#define MAX_SONARS 11
#define GPIOR0_ADDR 0x3E
#define GPIOR1_ADDR 0x4A
#define GPIOR2_ADDR 0x4B
#define UCSR0B_ADDR 0xC1
#define RXEN_BIT 4
#define UCSR1B_ADDR 0xC9

/* datasheet facts of the models */
#define HCSR04_MIN_TRIGGER_US 10
#define HCSR04_ECHO_DELAY_US 460     /* trigger fall to echo rise: the 8 x 40 kHz burst and set-up (modules measure 0.4-0.5 ms) */
#define HCSR04_US_PER_CM 58
#define HCSR04_NO_ECHO_US 38000      /* echo pin high this long when nothing is heard */
#define MB1240_MIN_RX_US 20          /* RX held high longer than this commands a reading */
#define MB1240_PW_DELAY_US 1000      /* RX rise to PW rise: the datasheet gives none, assumed */
#define MB1240_US_PER_CM 58          /* XL-MaxSonar-EZ datasheet: PW scale 58 us per cm */
#define MB1240_MIN_CM 20
#define MB1240_MAX_CM 765
#define NEO6M_PERIOD_US 200000       /* 5 Hz */
#define NEO6M_BAUD 9600
#define AK8963_PERIOD_US 10000       /* continuous measurement mode 2: 100 Hz */
#define MPU_ADDR 0x68
#define AK_ADDR 0x0C

#define RANGE_NO_ECHO 0
#define RANGE_INVALID 0xFFFF
#define KIND_HCSR04 0
#define KIND_MB1240 1

static avr_t *avr;
static FILE *events;
static uint32_t rng_state = 1u;

static uint32_t rnd(void)   /* xorshift32 (13, 17, 5), as host.periph.Xorshift32 */
{
	uint32_t x = rng_state;
	x ^= x << 13;
	x ^= x >> 17;
	x ^= x << 5;
	rng_state = x;
	return x;
}

/* ---- the host's truth (message 'S') ------------------------------------------------------ */
struct truth {
	uint16_t range_cm[MAX_SONARS];   /* RANGE_INVALID: dead (no pulse); RANGE_NO_ECHO: nothing in range */
	int16_t accel[3], gyro[3], mag[3];   /* host counts at the host's full scale; mag sensitivity-adjusted */
	uint8_t gyro_fs, accel_fs;       /* the host's full-scale codes */
	uint8_t imu_nack;                /* bit 0: the MPU-9250 does not acknowledge; bit 1: the AK8963 */
	int32_t lat_e7, lon_e7;
	uint8_t fix, sats;
	uint16_t speed_cm_s, course_cdeg;
	uint16_t gps_noise_permille;     /* each UART1 byte gets a bit flipped with this probability */
	uint16_t rc_us[8];               /* 0: channel absent; all 0: no PPM signal */
	uint8_t ppm_drop;                /* index of a rising edge missing from every frame; 255 none */
	uint16_t ppm_extra_us;           /* a spurious pulse this far into every frame's first channel; 0 none */
	uint8_t ppm_every;               /* the glitches hit one frame in this many (0, 1: every frame) */
};
static struct truth T;

/* ---- config (message 'C') ---------------------------------------------------------------- */
static uint8_t n_sonars;
static uint8_t sonar_kind[MAX_SONARS];
static double gyro_lsb[4], accel_lsb[4];
static uint8_t asa[3];
static uint32_t ppm_frame_us = 22500, ppm_pulse_us = 400;

/* ---- pins ---------------------------------------------------------------------------------- */
struct pinref { char port; uint8_t bit; };
static const struct pinref TRIG_PINS[MAX_SONARS] = {
	{'A', 0}, {'A', 1}, {'A', 2}, {'A', 3}, {'A', 4}, {'A', 5}, {'A', 6}, {'A', 7},
	{'C', 7}, {'C', 6}, {'C', 5} };
static const struct pinref ECHO_PINS[MAX_SONARS] = {
	{'K', 0}, {'K', 1}, {'K', 2}, {'K', 3}, {'K', 4}, {'K', 5}, {'K', 6}, {'K', 7},
	{'B', 4}, {'B', 5}, {'B', 6} };
static const struct pinref SERVO_PINS[4] = { {'E', 3}, {'H', 3}, {'H', 4}, {'H', 5} };
static const struct pinref PPM_PIN = { 'E', 4 };

static avr_irq_t *pin_irq(struct pinref p)
{
	return avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(p.port), p.bit);
}

/* ---- sonars ---------------------------------------------------------------------------------- */
struct sonar {
	int i;
	avr_irq_t *echo;
	int trig_level;
	avr_cycle_count_t trig_rise, trig_at, rise_at;
	int busy;
	int32_t pulse_cm;     /* what the pulse in flight encodes, -1 no echo */
	int32_t last_cm;      /* what the last finished pulse encoded, -2 none */
	avr_cycle_count_t last_fall;
};
static struct sonar sonars[MAX_SONARS];

/* simavr 1.6 does not wire PORTK's pin-change interrupt (PCINT16..23 -> PCINT2_vect) on the
 * ATmega2560: the harness raises it as the chip does, when an enabled pin changes (PCMSK2). */
#define PCICR_ADDR 0x68
#define PCIFR_ADDR 0x3B
#define PCMSK2_ADDR 0x6D
#define PCINT2_VECTOR 11
static avr_int_vector_t pcint2_vec = {
	.vector = PCINT2_VECTOR,
	.enable = AVR_IO_REGBIT(PCICR_ADDR, 2),
	.raised = AVR_IO_REGBIT(PCIFR_ADDR, 2),
};

static void echo_set(struct sonar *s, int level)
{
	avr_raise_irq(s->echo, level);
	struct pinref p = ECHO_PINS[s->i];
	if (p.port == 'K' && (avr->data[PCMSK2_ADDR] & (1 << p.bit)))
		avr_raise_interrupt(avr, &pcint2_vec);
}

static avr_cycle_count_t echo_fall(avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)a;
	struct sonar *s = param;
	echo_set(s, 0);
	s->busy = 0;
	s->last_cm = s->pulse_cm;
	s->last_fall = when;
	if (events)
		fprintf(events, "ECHO %d %llu %llu %llu %llu %d\n", s->i, (unsigned long long)s->trig_rise,
		        (unsigned long long)s->trig_at,
		        (unsigned long long)s->rise_at, (unsigned long long)when, (int)s->pulse_cm);
	return 0;
}

static avr_cycle_count_t echo_rise(avr_t *a, avr_cycle_count_t when, void *param)
{
	struct sonar *s = param;
	uint32_t width_us;
	uint16_t r = T.range_cm[s->i];   /* the range at the moment the sound comes back */
	s->rise_at = when;
	if (sonar_kind[s->i] == KIND_MB1240) {   /* nothing in range: the maximum range is reported */
		uint32_t cm = (r == RANGE_NO_ECHO || r > MB1240_MAX_CM) ? MB1240_MAX_CM : r < MB1240_MIN_CM ? MB1240_MIN_CM : r;
		width_us = cm * MB1240_US_PER_CM;
		s->pulse_cm = (int32_t)cm;
	} else if (r == RANGE_NO_ECHO) {
		width_us = HCSR04_NO_ECHO_US;
		s->pulse_cm = -1;
	} else {
		width_us = (uint32_t)r * HCSR04_US_PER_CM;
		s->pulse_cm = r;
	}
	echo_set(s, 1);
	avr_cycle_timer_register(a, US(width_us), echo_fall, s);
	return 0;
}

static void start_reading(struct sonar *s, avr_cycle_count_t delay)
{
	if (s->busy || T.range_cm[s->i] == RANGE_INVALID)
		return;   /* dead: no pulse at all */
	s->busy = 1;
	s->trig_at = avr->cycle;
	avr_cycle_timer_register(avr, delay, echo_rise, s);
}

static void trig_changed(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	struct sonar *s = param;
	int level = value ? 1 : 0;
	if (level == s->trig_level)
		return;
	s->trig_level = level;
	if (level) {
		s->trig_rise = avr->cycle;
		return;
	}
	avr_cycle_count_t high = avr->cycle - s->trig_rise;
	if (sonar_kind[s->i] == KIND_MB1240) {
		if (high > US(MB1240_MIN_RX_US))
			start_reading(s, s->trig_rise + US(MB1240_PW_DELAY_US) - avr->cycle);
	} else if (high >= US(HCSR04_MIN_TRIGGER_US)) {
		start_reading(s, US(HCSR04_ECHO_DELAY_US));
	}
}

/* ---- servo capture ------------------------------------------------------------------------- */
struct servo {
	int k, level;
	avr_cycle_count_t rise;
	uint32_t width_x100;   /* us x 100 of the last finished pulse; 0 none */
	uint32_t pulses;
};
static struct servo servos[4];

static void servo_changed(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq;
	struct servo *s = param;
	int level = value ? 1 : 0;
	if (level == s->level)
		return;
	s->level = level;
	if (level) {
		s->rise = avr->cycle;
		return;
	}
	avr_cycle_count_t c = avr->cycle - s->rise;
	s->width_x100 = (uint32_t)((c * 100 + CYC_PER_US / 2) / CYC_PER_US);
	s->pulses++;
	if (events)
		fprintf(events, "SERVO %d %llu %llu %u\n", s->k, (unsigned long long)s->rise,
		        (unsigned long long)avr->cycle, s->width_x100);
}

/* ---- PPM ------------------------------------------------------------------------------------- */
static avr_irq_t *ppm_irq;
static uint32_t ppm_edge_us[11];     /* this frame's rising edges, us from its start */
static int ppm_edges, ppm_k;
static uint32_t ppm_len_us;          /* this frame's length */
static uint32_t ppm_frames;
static avr_cycle_count_t ppm_frame_start;

static avr_cycle_count_t ppm_fall(avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)a; (void)when; (void)param;
	avr_raise_irq(ppm_irq, 0);
	return 0;
}

/* the next frame from the sticks: a pulse starts every channel width, then the sync gap fills
 * the frame; glitches: a missing rising edge (ppm_drop), a spurious one (ppm_extra_us) */
static void ppm_build_frame(void)
{
	int n = 0;
	while (n < 8 && T.rc_us[n])
		n++;
	ppm_edges = 0;
	if (n == 0)
		return;   /* no signal: the line stays low */
	uint32_t rises[10], t = 0;
	ppm_frames++;
	int glitch = T.ppm_every <= 1 || ppm_frames % T.ppm_every == 0;
	uint8_t drop = glitch ? T.ppm_drop : 255;
	uint16_t extra_us = glitch ? T.ppm_extra_us : 0;
	int m = 0;
	rises[m++] = 0;
	for (int k = 0; k < n; k++) {
		t += T.rc_us[k];
		rises[m++] = t;
	}
	int extra_done = !extra_us;
	for (int k = 0; k < m; k++) {
		if (!extra_done && extra_us < rises[k]) {
			ppm_edge_us[ppm_edges++] = extra_us;
			extra_done = 1;
		}
		ppm_edge_us[ppm_edges++] = rises[k];
	}
	if (!extra_done)
		ppm_edge_us[ppm_edges++] = extra_us;
	if (drop < ppm_edges) {
		for (int k = drop; k + 1 < ppm_edges; k++)
			ppm_edge_us[k] = ppm_edge_us[k + 1];
		ppm_edges--;
	}
	ppm_len_us = t + 3000 > ppm_frame_us ? t + 3000 : ppm_frame_us;
}

static avr_cycle_count_t ppm_tick(avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)param;
	if (ppm_k == 0) {
		ppm_frame_start = when;
		ppm_build_frame();
		if (events) {
			fprintf(events, "PPM %llu %u", (unsigned long long)when, ppm_len_us);
			for (int k = 0; k < ppm_edges; k++)
				fprintf(events, " %u", ppm_edge_us[k]);
			fprintf(events, "\n");
		}
		if (!ppm_edges)
			return when + US(ppm_frame_us);
	}
	avr_raise_irq(ppm_irq, 1);
	avr_cycle_timer_register(a, US(ppm_pulse_us), ppm_fall, NULL);
	ppm_k++;
	if (ppm_k < ppm_edges)
		return ppm_frame_start + US(ppm_edge_us[ppm_k]);
	ppm_k = 0;
	return ppm_frame_start + US(ppm_len_us);
}

/* ---- MPU-9250 + AK8963 on TWI ------------------------------------------------------------- */
static avr_irq_t *twi_irq_in;        /* our replies into the AVR's TWI */
static avr_irq_t twi_self[2];        /* [0] receives the AVR's TWI output */
static uint8_t mpu[128], ak[32];
static uint8_t twi_sel;              /* 7-bit address selected, 0 none */
static int twi_reg_set;              /* the first written byte of a transfer is the register */
static uint8_t twi_reg;
static avr_cycle_count_t ak_taken;   /* when the last sample was read */
static int ak_taken_valid;
static int ak_ready_now;            /* DRDY as of this read transfer's start */

static int16_t clamp16(long v)
{
	return (int16_t)(v > 32767 ? 32767 : v < -32768 ? -32768 : v);
}

/* counts at one sensitivity (LSB per unit) -> the same quantity at another, rounded half away
 * from zero and saturated (a chip at a smaller full scale clips) */
static int16_t rescale(int16_t counts, double lsb_from, double lsb_to)
{
	double v = counts * lsb_to / lsb_from;
	return clamp16(v >= 0 ? (long)(v + 0.5) : -(long)(-v + 0.5));
}

static void put_be(uint8_t *r, int16_t v) { r[0] = (uint8_t)((uint16_t)v >> 8); r[1] = (uint8_t)v; }

/* the MPU's data registers from the truth at the full scale the firmware configured */
static void mpu_latch(void)
{
	int gfs = (mpu[0x1B] >> 3) & 3, afs = (mpu[0x1C] >> 3) & 3;
	for (int i = 0; i < 3; i++) {
		put_be(&mpu[0x3B + 2 * i], rescale(T.accel[i], accel_lsb[T.accel_fs & 3], accel_lsb[afs]));
		put_be(&mpu[0x43 + 2 * i], rescale(T.gyro[i], gyro_lsb[T.gyro_fs & 3], gyro_lsb[gfs]));
	}
	put_be(&mpu[0x41], 0);
}

/* the raw count the chip measures for an adjusted one: the inverse of the datasheet's (8.3.11)
 * H_adj = H * (ASA + 128) / 256, rounded half away from zero */
static int16_t ak_raw(int16_t adjusted, uint8_t asa_i)
{
	long adj = asa_i + 128, v = (long)adjusted * 256;
	return clamp16(v >= 0 ? (v + adj / 2) / adj : -((-v + adj / 2) / adj));
}

static uint32_t ak_period_us(void)
{
	uint8_t mode = ak[0x0A] & 0x0F;
	return mode == 0x06 ? AK8963_PERIOD_US : mode == 0x02 ? 125000 : 0;   /* continuous 2 / 1 */
}

/* a new sample is ready one period after the previous one was read (ST2), or at once */
static int ak_ready(void)
{
	uint32_t p = ak_period_us();
	return p && (!ak_taken_valid || avr->cycle - ak_taken >= US(p));
}

static void ak_write(uint8_t reg, uint8_t v)
{
	if (reg == 0x0A) {
		ak[0x0A] = v;
		ak_taken_valid = 0;
	} else if (reg < sizeof(ak)) {
		ak[reg] = v;
	}
}

static void mpu_write(uint8_t reg, uint8_t v)
{
	if (reg < sizeof(mpu) && reg != 0x75)
		mpu[reg] = v;
	if (reg == 0x6B && (v & 0x80)) {   /* H_RESET */
		memset(mpu, 0, sizeof(mpu));
		mpu[0x6B] = 0x01;
	}
}

static uint8_t ak_read(uint8_t a)
{
	if (a >= 0x10 && a <= 0x12)
		return (ak[0x0A] == 0x0F) ? asa[a - 0x10] : 0;   /* fuse ROM access mode only */
	if (a == 0x02)
		return ak_ready_now ? 0x01 : 0x00;
	if (a >= 0x03 && a < 0x09) {
		int16_t raw = ak_raw(T.mag[(a - 0x03) >> 1], asa[(a - 0x03) >> 1]);
		return (a - 0x03) & 1 ? (uint8_t)((uint16_t)raw >> 8) : (uint8_t)raw;
	}
	if (a == 0x09) {
		int over = 0;
		for (int i = 0; i < 3; i++) {
			long adj = (long)ak_raw(T.mag[i], asa[i]);
			if (adj > 32760 || adj < -32760)
				over = 1;
		}
		if (ak_ready_now) {   /* reading ST2 ends the sample */
			ak_taken = avr->cycle;
			ak_taken_valid = 1;
		}
		return (uint8_t)((ak[0x0A] & 0x10) | (over ? 0x08 : 0));   /* BITM mirrors CNTL1.BIT; HOFL */
	}
	return a < sizeof(ak) ? ak[a] : 0;
}

static uint8_t twi_read_byte(void)
{
	uint8_t v;
	if (twi_sel == MPU_ADDR) {
		mpu_latch();
		v = twi_reg == 0x75 ? 0x71 : mpu[twi_reg & 0x7F];
	} else {
		v = ak_read(twi_reg);
	}
	if (events)
		fprintf(events, "TWI %llu %02X R %02X %02X\n", (unsigned long long)avr->cycle, twi_sel, twi_reg, v);
	twi_reg++;
	return v;
}

static int twi_answers(uint8_t addr7)
{
	if (addr7 == MPU_ADDR)
		return !(T.imu_nack & 1);
	/* the AK8963 is reached through the MPU's bypass */
	return addr7 == AK_ADDR && (mpu[0x37] & 0x02) && !(T.imu_nack & 2);
}

static void twi_from_avr(struct avr_irq_t *irq, uint32_t value, void *param)
{
	(void)irq; (void)param;
	avr_twi_msg_irq_t m;
	m.u.v = value;
	if (m.u.twi.msg & TWI_COND_STOP)
		twi_sel = 0;
	if (m.u.twi.msg & TWI_COND_START) {
		twi_sel = 0;
		uint8_t a7 = m.u.twi.addr >> 1;
		if (twi_answers(a7)) {
			twi_sel = a7;
			twi_reg_set = 0;
			ak_ready_now = a7 == AK_ADDR && ak_ready();
			avr_raise_irq(twi_irq_in, avr_twi_irq_msg(TWI_COND_ACK, m.u.twi.addr, 1));
		}
	}
	if (!twi_sel)
		return;
	if (m.u.twi.msg & TWI_COND_WRITE) {
		avr_raise_irq(twi_irq_in, avr_twi_irq_msg(TWI_COND_ACK, twi_sel << 1, 1));
		if (!twi_reg_set) {
			twi_reg = m.u.twi.data;
			twi_reg_set = 1;
		} else {
			if (events)
				fprintf(events, "TWI %llu %02X W %02X %02X\n", (unsigned long long)avr->cycle, twi_sel,
				        twi_reg, m.u.twi.data);
			if (twi_sel == MPU_ADDR)
				mpu_write(twi_reg, m.u.twi.data);
			else
				ak_write(twi_reg, m.u.twi.data);
			twi_reg++;
		}
	}
	if (m.u.twi.msg & TWI_COND_READ)
		avr_raise_irq(twi_irq_in, avr_twi_irq_msg(TWI_COND_READ, twi_sel << 1, twi_read_byte()));
}

/* ---- NEO-6M on UART1 -------------------------------------------------------------------------- */
static avr_irq_t *uart1_in;
static int uart1_xoff;
static char gps_q[512];
static int gps_head, gps_len;
static uint64_t gps_sentences;

static void nmea_put(const char *body)
{
	uint8_t cs = 0;
	for (const char *p = body; *p; p++)
		cs ^= (uint8_t)*p;
	char line[128];
	int n = snprintf(line, sizeof(line), "$%s*%02X\r\n", body, cs);
	if (n <= 0 || gps_len + n > (int)sizeof(gps_q))
		return;   /* the receiver's queue is full: the sentence is not sent */
	for (int k = 0; k < n; k++)
		gps_q[(gps_head + gps_len + k) % sizeof(gps_q)] = line[k];
	gps_len += n;
	gps_sentences++;
}

/* ddmm.mmmmm (lat, 2 degree digits) or dddmm.mmmmm (lon, 3) and the hemisphere */
static void coord(char *out, size_t n, int32_t e7, int deg_digits, char pos, char neg)
{
	char h = e7 < 0 ? neg : pos;
	uint32_t a = (uint32_t)(e7 < 0 ? -(int64_t)e7 : e7);
	uint32_t deg = a / 10000000u;
	uint32_t min_e5 = (uint32_t)(((uint64_t)(a % 10000000u) * 6u + 5u) / 10u);   /* minutes x 1e5 */
	if (min_e5 >= 6000000u) {
		deg++;
		min_e5 -= 6000000u;
	}
	snprintf(out, n, "%0*u%02u.%05u,%c", deg_digits, deg, min_e5 / 100000u, min_e5 % 100000u, h);
}

static char gps_sent[512];          /* the bytes raised into RXD1 since the last epoch (event log) */
static int gps_sent_len;

static void log_hex(const char *tag, const char *buf, int n)
{
	fprintf(events, "%s", tag);
	for (int k = 0; k < n; k++)
		fprintf(events, "%02X", (uint8_t)buf[k]);
	fprintf(events, "\n");
}

/* one navigation epoch: RMC then GGA (the NEO-6M's order), UTC = simulated time */
static avr_cycle_count_t gps_fix_out(avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)a; (void)param;
	uint64_t utc_ms = when / (F_CPU / 1000);
	uint64_t sec = utc_ms / 1000;
	char t[16], body[110], lat[24], lon[24];
	snprintf(t, sizeof(t), "%02u%02u%02u.%02u", (unsigned)((sec / 3600) % 24), (unsigned)((sec / 60) % 60),
	         (unsigned)(sec % 60), (unsigned)((utc_ms % 1000) / 10));
	int start = gps_len;
	if (T.fix) {
		coord(lat, sizeof(lat), T.lat_e7, 2, 'N', 'S');
		coord(lon, sizeof(lon), T.lon_e7, 3, 'E', 'W');
		uint32_t kn_x100 = ((uint32_t)T.speed_cm_s * 10000u + 2572u) / 5144u;   /* 1 kn = 51.44 cm/s */
		unsigned c = T.course_cdeg % 36000u;
		snprintf(body, sizeof(body), "GPRMC,%s,A,%s,%s,%u.%02u,%u.%02u,131226,,,A", t, lat, lon,
		         kn_x100 / 100, kn_x100 % 100, c / 100, c % 100);
		nmea_put(body);
		snprintf(body, sizeof(body), "GPGGA,%s,%s,%s,1,%02u,1.00,100.0,M,15.0,M,,", t, lat, lon, T.sats);
		nmea_put(body);
	} else {
		snprintf(body, sizeof(body), "GPRMC,%s,V,,,,,,,131226,,,N", t);
		nmea_put(body);
		snprintf(body, sizeof(body), "GPGGA,%s,,,,,0,%02u,99.99,,,,,,", t, T.sats);
		nmea_put(body);
	}
	if (events) {
		log_hex("U1 ", gps_sent, gps_sent_len);
		gps_sent_len = 0;
		char burst[300];
		int n = gps_len - start;
		for (int k = 0; k < n && k < (int)sizeof(burst); k++)
			burst[k] = gps_q[(gps_head + start + k) % sizeof(gps_q)];
		fprintf(events, "NMEA %llu %llu %d %ld %ld %u %u %u ", (unsigned long long)when,
		        (unsigned long long)utc_ms, T.fix, (long)T.lat_e7, (long)T.lon_e7, T.sats, T.speed_cm_s,
		        T.course_cdeg);
		log_hex("", burst, n);
	}
	return when + US(NEO6M_PERIOD_US);
}

static avr_cycle_count_t gps_byte_out(avr_t *a, avr_cycle_count_t when, void *param)
{
	(void)a; (void)param;
	if (gps_len && !uart1_xoff && (avr->data[UCSR1B_ADDR] & (1 << RXEN_BIT))) {
		uint8_t b = (uint8_t)gps_q[gps_head];
		gps_head = (gps_head + 1) % (int)sizeof(gps_q);
		gps_len--;
		if (T.gps_noise_permille) {   /* line noise: one bit of this byte flipped */
			if (rnd() % 1000 < T.gps_noise_permille)
				b ^= (uint8_t)(1u << (rnd() & 7));
		}
		avr_raise_irq(uart1_in, b);
		if (events && gps_sent_len < (int)sizeof(gps_sent))
			gps_sent[gps_sent_len++] = (char)b;
	}
	return when + (F_CPU * 10 + NEO6M_BAUD / 2) / NEO6M_BAUD;   /* 10 bit times: start, 8 data, stop */
}

static void uart1_xon_cb(struct avr_irq_t *irq, uint32_t v, void *p) { (void)irq; (void)v; (void)p; uart1_xoff = 0; }
static void uart1_xoff_cb(struct avr_irq_t *irq, uint32_t v, void *p) { (void)irq; (void)v; (void)p; uart1_xoff = 1; }

/* ---- UART0 (host link) and UART2 (TELEM) ----------------------------------------------------- */
static avr_irq_t *uart0_in;
static int uart0_xoff;
static uint8_t u0_in[4096];
static int u0_in_head, u0_in_len;
static uint8_t u0_out[8192], u2_out[65536];
static int u0_out_len, u2_out_len;
static uint64_t u2_dropped;

static void uart0_push(void)
{
	if (!(avr->data[UCSR0B_ADDR] & (1 << RXEN_BIT)))
		return;
	while (!uart0_xoff && u0_in_head < u0_in_len)
		avr_raise_irq(uart0_in, u0_in[u0_in_head++]);
	if (u0_in_head == u0_in_len)
		u0_in_head = u0_in_len = 0;
}
static void uart0_xon_cb(struct avr_irq_t *irq, uint32_t v, void *p) { (void)irq; (void)v; (void)p; uart0_xoff = 0; uart0_push(); }
static void uart0_xoff_cb(struct avr_irq_t *irq, uint32_t v, void *p) { (void)irq; (void)v; (void)p; uart0_xoff = 1; }
static void uart0_out_cb(struct avr_irq_t *irq, uint32_t v, void *p)
{
	(void)irq; (void)p;
	if (u0_out_len < (int)sizeof(u0_out))
		u0_out[u0_out_len++] = (uint8_t)v;
}
static void uart2_out_cb(struct avr_irq_t *irq, uint32_t v, void *p)
{
	(void)irq; (void)p;
	if (u2_out_len < (int)sizeof(u2_out))
		u2_out[u2_out_len++] = (uint8_t)v;
	else
		u2_dropped++;
}

/* ---- probe ------------------------------------------------------------------------------------ */
enum { PROBE_RANGES, PROBE_FRESH, PROBE_OUT_US, PROBE_MODE, PROBE_FLAGS, PROBE_N };
static uint16_t probe_addr[PROBE_N];
static avr_cycle_count_t step_begin;
static uint32_t steps_in_run;
static uint8_t last_mode = 0xFF;
static uint16_t last_flags;
static uint16_t last_out_us[4];

static uint16_t sram16(uint16_t addr) { return (uint16_t)(avr->data[addr] | (avr->data[addr + 1] << 8)); }

static void step_end(void)
{
	if (!probe_addr[PROBE_MODE] || !probe_addr[PROBE_FLAGS] || !probe_addr[PROBE_OUT_US])
		return;
	last_mode = avr->data[probe_addr[PROBE_MODE]];
	last_flags = sram16(probe_addr[PROBE_FLAGS]);
	for (int k = 0; k < 4; k++)
		last_out_us[k] = sram16((uint16_t)(probe_addr[PROBE_OUT_US] + 2 * k));
	steps_in_run++;
	if (!events)
		return;
	fprintf(events, "STEP %llu %llu %u %u %u %u %u %u\n", (unsigned long long)step_begin,
	        (unsigned long long)avr->cycle, last_mode, last_flags, last_out_us[0], last_out_us[1],
	        last_out_us[2], last_out_us[3]);
	if (!probe_addr[PROBE_RANGES] || !probe_addr[PROBE_FRESH])
		return;
	uint16_t fresh = sram16(probe_addr[PROBE_FRESH]);
	for (int i = 0; i < n_sonars; i++)
		if (fresh & (1u << i))
			fprintf(events, "RANGE %d %u %d\n", i, sram16((uint16_t)(probe_addr[PROBE_RANGES] + 2 * i)),
			        (int)sonars[i].last_cm);
}

static void gpior0_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
	(void)param;
	a->data[addr] = v;
	if (v >= 200 && v < 200 + PROBE_N)
		probe_addr[v - 200] = (uint16_t)(a->data[GPIOR1_ADDR] | (a->data[GPIOR2_ADDR] << 8));
	else if (v == 210)
		step_begin = a->cycle;
	else if (v == 211)
		step_end();
}

/* simavr 1.6 applies a fast-PWM OCR write only when the 16-bit value differs from the one before
 * the LOW byte's write, which comes second: a change that leaves the low byte as it was (1196 ->
 * 1324 us: 0x0957 -> 0x0A57 ticks) is lost until the next reconfiguration. The chip latches
 * both bytes. On the high byte's write (the first) the harness flips the stored low byte, so the
 * firmware's low-byte write that follows always reads as a change. */
static const uint16_t SERVO_OCR_HIGH[4] = { 0x99, 0xA9, 0xAB, 0xAD };   /* OCR3AH, OCR4AH, OCR4BH, OCR4CH */

static void ocr_high_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
	(void)param;
	a->data[addr] = v;
	a->data[addr - 1] ^= 0xFF;
}

static void no_sleep(struct avr_t *a, avr_cycle_count_t how_long) { (void)a; (void)how_long; }

/* ---- the lockstep link ------------------------------------------------------------------------ */
static void read_exact(void *buf, size_t n)
{
	uint8_t *p = buf;
	while (n) {
		ssize_t r = read(0, p, n);
		if (r < 0 && errno == EINTR)
			continue;
		if (r <= 0)
			exit(0);   /* the host went away */
		p += r;
		n -= (size_t)r;
	}
}

static void write_exact(const void *buf, size_t n)
{
	const uint8_t *p = buf;
	while (n) {
		ssize_t w = write(1, p, n);
		if (w < 0 && errno == EINTR)
			continue;
		if (w <= 0)
			exit(0);
		p += w;
		n -= (size_t)w;
	}
}

static uint8_t rd8(void) { uint8_t v; read_exact(&v, 1); return v; }
static uint16_t rd16(void) { uint8_t b[2]; read_exact(b, 2); return (uint16_t)(b[0] | (b[1] << 8)); }
static uint32_t rd32(void) { uint8_t b[4]; read_exact(b, 4); return (uint32_t)b[0] | ((uint32_t)b[1] << 8) | ((uint32_t)b[2] << 16) | ((uint32_t)b[3] << 24); }
static float rdf(void) { uint32_t u = rd32(); float f; memcpy(&f, &u, 4); return f; }

/* 'C': n:u8 kind[n]:u8 gyro_lsb[4]:f32 accel_lsb[4]:f32 asa[3]:u8 ppm_frame_us:u32 ppm_pulse_us:u32 seed:u32 */
static void read_config(void)
{
	n_sonars = rd8();
	if (n_sonars > MAX_SONARS) {
		fprintf(stderr, "flight_harness: %u sonars, the board has pins for %d\n", n_sonars, MAX_SONARS);
		exit(2);
	}
	for (int i = 0; i < n_sonars; i++)
		sonar_kind[i] = rd8();
	for (int k = 0; k < 4; k++)
		gyro_lsb[k] = rdf();
	for (int k = 0; k < 4; k++)
		accel_lsb[k] = rdf();
	for (int k = 0; k < 3; k++)
		asa[k] = rd8();
	ppm_frame_us = rd32();
	ppm_pulse_us = rd32();
	rng_state = rd32();
	if (!rng_state)
		rng_state = 1;
}

/* 'S': range_cm[n]:u16 accel[3] gyro[3] mag[3]:i16 gyro_fs accel_fs imu_nack:u8 lat lon:i32
 *      fix sats:u8 speed_cm_s course_cdeg gps_noise_permille:u16 rc_us[8]:u16 ppm_drop:u8 ppm_extra_us:u16 ppm_every:u8 */
static void read_truth(void)
{
	for (int i = 0; i < n_sonars; i++)
		T.range_cm[i] = rd16();
	for (int k = 0; k < 3; k++) T.accel[k] = (int16_t)rd16();
	for (int k = 0; k < 3; k++) T.gyro[k] = (int16_t)rd16();
	for (int k = 0; k < 3; k++) T.mag[k] = (int16_t)rd16();
	T.gyro_fs = rd8();
	T.accel_fs = rd8();
	T.imu_nack = rd8();
	T.lat_e7 = (int32_t)rd32();
	T.lon_e7 = (int32_t)rd32();
	T.fix = rd8();
	T.sats = rd8();
	T.speed_cm_s = rd16();
	T.course_cdeg = rd16();
	T.gps_noise_permille = rd16();
	for (int k = 0; k < 8; k++)
		T.rc_us[k] = rd16();
	T.ppm_drop = rd8();
	T.ppm_extra_us = rd16();
	T.ppm_every = rd8();
}

static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }

/* 'R' answer: cycle:u64 steps:u32 mode:u8 flags:u16 out_us[4]:u16 servo_x100[4]:u32
 *             servo_pulses[4]:u32 n0:u16 uart0[n0] n2:u32 telem[n2] */
static void send_report(void)
{
	uint8_t h[8 + 4 + 1 + 2 + 8 + 16 + 16];
	uint64_t c = avr->cycle;
	memcpy(h, &c, 8);
	memcpy(h + 8, &steps_in_run, 4);
	h[12] = last_mode;
	put16(h + 13, last_flags);
	for (int k = 0; k < 4; k++)
		put16(h + 15 + 2 * k, last_out_us[k]);
	for (int k = 0; k < 4; k++) {
		memcpy(h + 23 + 4 * k, &servos[k].width_x100, 4);
		memcpy(h + 39 + 4 * k, &servos[k].pulses, 4);
	}
	write_exact(h, sizeof(h));
	uint8_t n0[2];
	put16(n0, (uint16_t)u0_out_len);
	write_exact(n0, 2);
	write_exact(u0_out, (size_t)u0_out_len);
	uint32_t n2 = (uint32_t)u2_out_len;
	write_exact(&n2, 4);
	write_exact(u2_out, n2);
	u0_out_len = u2_out_len = 0;
	steps_in_run = 0;
}

static int run_for(uint32_t us)
{
	avr_cycle_count_t end = avr->cycle + US(us);
	while (avr->cycle < end) {
		int state = avr_run(avr);
		if (state == cpu_Done || state == cpu_Crashed)
			return state;
		if (u0_in_len)
			uart0_push();
	}
	return 0;
}

static void wire(void)
{
	for (int i = 0; i < n_sonars; i++) {
		struct sonar *s = &sonars[i];
		s->i = i;
		s->echo = pin_irq(ECHO_PINS[i]);
		s->last_cm = -2;
		avr_irq_register_notify(pin_irq(TRIG_PINS[i]), trig_changed, s);
	}
	avr_register_vector(avr, &pcint2_vec);
	for (int k = 0; k < 4; k++) {
		servos[k].k = k;
		avr_irq_register_notify(pin_irq(SERVO_PINS[k]), servo_changed, &servos[k]);
	}
	ppm_irq = pin_irq(PPM_PIN);
	avr_cycle_timer_register(avr, US(ppm_frame_us), ppm_tick, NULL);

	/* TWI: the AVR's output irq into ours, our replies into its input */
	const char *names[2] = { "twi.in", "twi.out" };
	avr_init_irq(&avr->irq_pool, twi_self, 0, 2, names);
	avr_irq_register_notify(twi_self, twi_from_avr, NULL);
	avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), twi_self);
	twi_irq_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);

	uint32_t f = 0;
	const char uarts[3] = { '0', '1', '2' };
	for (int u = 0; u < 3; u++) {
		avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS(uarts[u]), &f);
		f &= ~(AVR_UART_FLAG_POLL_SLEEP | AVR_UART_FLAG_STDIO);
		avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS(uarts[u]), &f);
	}
	uart0_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), uart0_out_cb, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), uart0_xon_cb, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), uart0_xoff_cb, NULL);
	uart1_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('1'), UART_IRQ_INPUT);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('1'), UART_IRQ_OUT_XON), uart1_xon_cb, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('1'), UART_IRQ_OUT_XOFF), uart1_xoff_cb, NULL);
	avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('2'), UART_IRQ_OUTPUT), uart2_out_cb, NULL);
	avr_cycle_timer_register(avr, US(NEO6M_PERIOD_US), gps_fix_out, NULL);
	avr_cycle_timer_register(avr, US(1000), gps_byte_out, NULL);
	avr_register_io_write(avr, GPIOR0_ADDR, gpior0_write, NULL);
	for (int k = 0; k < 4; k++)
		avr_register_io_write(avr, SERVO_OCR_HIGH[k], ocr_high_write, NULL);
}

int main(int argc, char **argv)
{
	const char *elf = NULL;
	long stack_from = -1;
	for (int i = 1; i < argc; i++) {
		if (!strcmp(argv[i], "--events") && i + 1 < argc) {
			events = fopen(argv[++i], "w");
			if (!events) { perror("flight_harness: --events"); return 2; }
		} else if (!strcmp(argv[i], "--stack-from") && i + 1 < argc) {
			stack_from = strtol(argv[++i], NULL, 0);
		} else if (argv[i][0] == '-') {
			fprintf(stderr, "usage: flight_harness [--events FILE] [--stack-from ADDR] flight.elf\n");
			return 2;
		} else {
			elf = argv[i];
		}
	}
	if (!elf) {
		fprintf(stderr, "usage: flight_harness [--events FILE] [--stack-from ADDR] flight.elf\n");
		return 2;
	}
	elf_firmware_t fw;
	memset(&fw, 0, sizeof(fw));
	if (elf_read_firmware(elf, &fw) != 0) {
		fprintf(stderr, "flight_harness: cannot read ELF '%s' (build it with `make avr-build`)\n", elf);
		return 2;
	}
	avr = avr_make_mcu_by_name("atmega2560");
	avr_init(avr);
	avr->log = 1;   /* LOG_ERROR: simavr says when it runs out of cycle timers */
	fw.frequency = F_CPU;
	avr_load_firmware(avr, &fw);
	avr->frequency = F_CPU;
	avr->sleep = no_sleep;
	memset(mpu, 0, sizeof(mpu));
	mpu[0x6B] = 0x01;
	memset(ak, 0, sizeof(ak));
	ak[0x00] = 0x48;   /* WIA */

	int configured = 0, state = 0;
	for (;;) {
		uint8_t t = rd8();
		if (t == 'C') {
			read_config();
			if (!configured)
				wire();
			configured = 1;
		} else if (t == 'S') {
			read_truth();
		} else if (t == 'U') {
			uint16_t n = rd16();
			uint8_t buf[1024];
			if (n > sizeof(buf) || u0_in_len + n > (int)sizeof(u0_in)) {
				fprintf(stderr, "flight_harness: UART0 input of %u bytes overflows its queue\n", n);
				return 2;
			}
			read_exact(buf, n);
			memcpy(u0_in + u0_in_len, buf, n);
			u0_in_len += n;
		} else if (t == 'R') {
			uint32_t us = rd32();
			if (!configured) {
				fprintf(stderr, "flight_harness: 'R' before 'C'\n");
				return 2;
			}
			if (!state)
				state = run_for(us);
			send_report();
		} else if (t == 'Q') {
			break;
		} else {
			fprintf(stderr, "flight_harness: unknown message type 0x%02X\n", t);
			return 2;
		}
	}
	if (events)
		fclose(events);
	if (stack_from > 0 && stack_from <= avr->ramend) {
		long a = stack_from;
		while (a <= avr->ramend && avr->data[a] == 0xC5)
			a++;
		fprintf(stderr, "STACK %ld\n", (long)avr->ramend - a + 1);
	}
	fprintf(stderr, "flight_harness: stopped at cycle %llu (%s)\n", (unsigned long long)avr->cycle,
	        state == cpu_Crashed ? "crashed" : state == cpu_Done ? "done" : "quit");
	avr_terminate(avr);
	return state == cpu_Crashed ? 1 : 0;
}

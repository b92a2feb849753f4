/* QEMU mps2-an386 (ARM AN386, Cortex-M4): ZBT SSRAM1, 4 MB at 0x00000000, holds code (QEMU loads
   the ELF there; on the FPGA board it is the code memory), ZBT SSRAM2/3, 4 MB at 0x20000000, is
   data RAM. We use 256 KiB of the latter; static RAM must stay within the 16 KiB budget that
   firmware/ci.sh checks, the rest is stack. */
/* The top MiB of the code memory is not the program's: a provisioning blob goes at 0x00300000
   (src/selftest.rs BLOB_ADDR, firmware/ci.sh's first-boot runs). */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 3M
  RAM   : ORIGIN = 0x20000000, LENGTH = 256K
}

/* STM32G474RE (NUCLEO-G474RE), dual-bank mode (the factory option bytes, DBANK = 1):
   flash 512 KiB at 0x08000000 in 2 KiB pages, bank 1 0x08000000..0x08040000, bank 2
   0x08040000..0x08080000. The last 16 KiB, 0x0807C000..0x08080000 (bank 2 pages 120..=127), are
   the module store (src/store_flash.rs), so FLASH ends below them and the linker can never place
   code or constants there. The 8 KiB below the store, 0x0807A000..0x0807C000, take a provisioning
   blob (src/main.rs BLOB_START, read once at boot): 512 - 16 - 8 = 488 KiB for the program.
   RAM: SRAM1 (80 KiB at 0x20000000), SRAM2 (16 KiB at 0x20014000) and the CCM SRAM (32 KiB at
   0x10000000, aliased at 0x20018000) form 128 KiB contiguous at 0x20000000. No DMA is used (DMA
   cannot reach CCM SRAM). The stack grows down from the top; ci.sh checks static RAM. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 488K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}

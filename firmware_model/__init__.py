"""firmware_model: the motor-drive MCU side — fixed-point and float controllers, tables, safety, C port."""

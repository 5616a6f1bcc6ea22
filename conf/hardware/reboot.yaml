# python -m hardware.reboot [ids=[3]]: Reboot instruction (0x08) to clear a servo's hardware error
defaults:
  - xl330
  - _self_
ids: null           # servo IDs to reboot; null: every ID of arm.ids

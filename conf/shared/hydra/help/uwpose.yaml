# The help of `uwpose train --help` and `uwpose evaluate --help` (each primary config
# sets app_name, header and footer). Hydra lists the groups of the app's own folder
# ($APP_CONFIG_GROUPS) but not those that hydra.searchpath adds: the resolver lists
# conf/shared's.
defaults:
  - default
  - _self_
template: |
  ${hydra.help.header}
  == Configuration groups ==
  Compose your configuration from those groups (group=option)

  $APP_CONFIG_GROUPS
  Shared by uwpose train and uwpose evaluate (conf/shared):
  ${uwpose_shared_groups:}

  == Config ==
  Override anything in the config (foo.bar=value)

  $CONFIG

  ${hydra.help.footer}

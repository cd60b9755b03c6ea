# Copyright 2026 The zshaper_ros Authors
# SPDX-License-Identifier: Apache-2.0
